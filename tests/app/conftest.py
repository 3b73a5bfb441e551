"""The app tests write ULogs with the io tests' writer (tests/io/io_ulog_writer.py)."""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "io"))
