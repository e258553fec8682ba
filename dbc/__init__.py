"""The rudder-bench CAN protocol, defined once: ``rudder_bench.dbc`` beside this file.

Both the bench drivers and the plant emulator load it from here, so it also works after a plain
``pip install``.
"""
from __future__ import annotations

from pathlib import Path
from typing import Final

DBC_PATH: Final[Path] = Path(__file__).with_name("rudder_bench.dbc")
