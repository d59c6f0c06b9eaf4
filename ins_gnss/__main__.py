"""`python -m ins_gnss ...` is `ins-gnss ...`."""
from .cli import console_main

console_main()
