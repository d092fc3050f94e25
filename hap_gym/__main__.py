"""`python -m hap_gym ...` runs the CLI (the same as the `hap-gym` script)."""

import sys

from hap_gym.cli import main

sys.exit(main())
