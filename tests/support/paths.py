"""Where the tests find the repository and the real recordings (which CI may not have)."""

from __future__ import annotations

from pathlib import Path

#: The repository's root folder.
REPO = Path(__file__).resolve().parents[2]
#: The real MID-360 recordings, beside the repository (``shared/data/real``); tests skip
#: without them.
REAL_DATA = REPO.parent / "shared/data/real"
