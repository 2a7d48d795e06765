"""``import _path`` first in every benchmark script: the repository root on ``sys.path``, not bench/.

``python bench/<script>.py`` puts bench/ first on ``sys.path``, where ``agents.py`` (the
planner benchmark) would shadow the ``agents`` package; spawned sweep workers inherit
the path too.
"""

import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != HERE]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))
