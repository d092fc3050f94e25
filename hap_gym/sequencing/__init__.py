"""sequencing."""
