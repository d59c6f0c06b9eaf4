"""`python -m ins_gnss ...` is `ins-gnss ...`."""
import sys

from .cli import main

sys.exit(main())
