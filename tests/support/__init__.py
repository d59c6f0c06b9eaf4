"""Helpers shared by the tests of tests/unit, tests/integration, tests/montecarlo and
tests/real_data: `from support.helpers import ...` (tests/conftest.py's folder is on sys.path,
so `support` imports from every test folder)."""
