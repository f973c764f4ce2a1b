"""The compiled kernels where numba cannot cache next to the package (read-only install).

numba caches compiled machine code in the module's ``__pycache__`` or, failing that, in
the user's cache directory; where neither is writable it refuses to decorate a
``cache=True`` function at all. A wheel in a read-only site-packages with a read-only home
must still run the compiled kernels (compiling them once per process). The test blocks
both locations with regular files (so that it holds as root too, whom permissions do not
stop) and runs a kernel in a fresh process on a copy of the package.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("numba")

PACKAGE = Path(__file__).resolve().parents[2] / "icp_rl"

CHILD = r"""
import json, os, sys
import numpy as np
import numba
from icp_rl.causal import _kernels
from icp_rl.causal.search.sets import SetPValues
loaded = _kernels.load_compiled_kernels()
rng = np.random.default_rng(0)
idx = np.array([[0, 1], [1, 2], [0, 3], [2, 3]], dtype=np.int64)
pv = rng.uniform(size=4)
store = SetPValues(4, [idx], [pv])
print(json.dumps({"loaded": loaded, "compiled": _kernels.max_excluding(idx, np.full(4, 2), pv,
                                                                        4).tolist(),
                  "reference": store.max_excluding().tolist(),
                  "cache_dir_after": numba.config.CACHE_DIR,
                  "module": _kernels.__file__}))
"""


def test_kernels_compile_without_a_writable_cache(tmp_path: Path) -> None:
    site = tmp_path / "site"
    shutil.copytree(PACKAGE, site / "icp_rl", ignore=shutil.ignore_patterns("__pycache__"))
    # a regular file where numba would create its cache directory: not writable for anyone
    (site / "icp_rl" / "causal" / "__pycache__").write_text("blocked")
    blocked = tmp_path / "not-a-directory"
    blocked.write_text("blocked")
    private_tmp = tmp_path / "tmp"
    private_tmp.mkdir()
    env = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_")}
    env.update(PYTHONPATH=str(site), PYTHONDONTWRITEBYTECODE="1", HOME=str(blocked / "home"),
               XDG_CACHE_HOME=str(blocked / "cache"), TMPDIR=str(private_tmp))
    env.pop("ICP_RL_NO_NUMBA", None)
    out = subprocess.run([sys.executable, "-c", CHILD], env=env, capture_output=True,
                         text=True, cwd=tmp_path, timeout=300)
    assert out.returncode == 0, out.stderr
    record = json.loads(out.stdout.strip().splitlines()[-1])
    assert record["module"].startswith(str(site))  # the copy ran, not the checkout
    assert record["loaded"] is True
    assert record["compiled"] == record["reference"]
    # the private cache was used for this module only: numba's setting is restored ...
    assert not record["cache_dir_after"]
    # ... and the per-process directory is removed at exit
    assert list(private_tmp.iterdir()) == []


FIRST_SEARCH = r"""
import logging, sys
import numpy as np
import icp_rl
logging.basicConfig(level=logging.INFO, stream=sys.stdout, format="LOG %(message)s")


class Terminal:  # stderr as a terminal, so that the bar is drawn
    def __init__(self, stream):
        self.stream = stream

    def write(self, text):
        return self.stream.write(text)

    def flush(self):
        self.stream.flush()

    def isatty(self):
        return True


sys.stderr = Terminal(sys.stderr)
rng = np.random.default_rng(0)
env = np.repeat([0, 1], 60)
X = rng.normal(size=(120, 17))
y = X[:, 0] + rng.normal(size=120)
icp_rl.icp(X, y, env, max_set_size=17, progress=True)   # 2^17 sets: loads the kernels
print("SECOND")
sys.stderr.write("\nSECOND\n")
icp_rl.icp(X, y, env, max_set_size=17, progress=True)   # already loaded: no note
"""


def test_first_large_search_says_it_loads_the_kernels() -> None:
    from icp_rl.causal._kernels import FIRST_COMPILE_NOTE

    env = {k: v for k, v in os.environ.items() if k != "ICP_RL_NO_NUMBA"}
    out = subprocess.run([sys.executable, "-c", FIRST_SEARCH], env=env, capture_output=True,
                         text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    first_log, second_log = out.stdout.split("SECOND")
    assert first_log.count(FIRST_COMPILE_NOTE) == 1 and FIRST_COMPILE_NOTE not in second_log
    # tqdm draws its bars on stderr: the note is on the first search's bar only
    bars = re.split(r"[\r\n]", out.stderr.split("SECOND")[0])
    noted = [i for i, b in enumerate(bars) if FIRST_COMPILE_NOTE in b]
    plain = [i for i, b in enumerate(bars) if "ICP:" in b and FIRST_COMPILE_NOTE not in b]
    assert noted and plain
    assert max(noted) < max(plain)  # the bar returns to plain "ICP" after the first chunk
