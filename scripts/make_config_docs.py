#!/usr/bin/env python3
"""Write docs/configuration.md from ins_gnss/config.py (its _SCHEMA and module docstring).

    python scripts/make_config_docs.py            # rewrite docs/configuration.md
    python scripts/make_config_docs.py --check    # exit 1 when the committed page differs

The work is ins_gnss.config_docs (also `python -m ins_gnss.config_docs`);
tests/integration/test_config_docs.py regenerates the page and fails when the committed file differs, so the page cannot drift from
the code: change config.py, then run this script and commit both.
"""
from __future__ import annotations

import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from ins_gnss.config_docs import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main())
