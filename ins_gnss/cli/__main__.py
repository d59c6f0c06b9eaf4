"""`python -m ins_gnss.cli ...` is `ins-gnss ...`."""
from . import console_main

console_main()
