"""Client-library smoke tests (``make test-clients``): each client's tests need that client's venv.

Only ``test_<client>_*.py`` for the client named by ``SEGARM_CLIENT`` (sb3, torchrl, benchmarl, rllib) are
collected; without it (plain ``make test``, which recurses into tests/ with the main venv) nothing here is.
The examples they run live in examples/clients/ (clientlib.load_example imports one by path).
"""

import os
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

CLIENT = os.environ.get("SEGARM_CLIENT", "")
_HERE = Path(__file__).parent
collect_ignore_glob = [p.name for p in _HERE.glob("test_*.py") if not (CLIENT and p.name.startswith(f"test_{CLIENT}_"))]
