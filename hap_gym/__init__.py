"""hap-gym: robot task sequencing on a PyBullet bookshelf, with HAP as the expert policy."""

__version__ = "0.1.0"
