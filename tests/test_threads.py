"""BLAS thread limit of the library's numerics (gearbox.core.threads)."""
import numpy as np
import pytest

from gearbox.core import threads


def test_limit_parsing(monkeypatch):
    monkeypatch.delenv(threads.ENVIRONMENT_VARIABLE, raising=False)
    assert threads.blas_thread_limit() == threads.DEFAULT_THREADS == 1
    for raw, want in (("3", 3), ("all", None), ("0", None), ("x", 1), ("-2", 1)):
        monkeypatch.setenv(threads.ENVIRONMENT_VARIABLE, raw)
        assert threads.blas_thread_limit() == want


SCRIPT = """
import numpy as np, threadpoolctl
from gearbox.core import threads
np.ones((2, 2)) @ np.ones((2, 2))
blas = lambda: [p["num_threads"] for p in threadpoolctl.threadpool_info() if p["user_api"] == "blas"]
with threadpoolctl.threadpool_limits(limits=2, user_api="blas"):
    before = blas()
    with threads.limited_blas_threads():
        inside = blas()
    print(before, inside, blas())
"""


@pytest.mark.parametrize("env, expect_inside_one", [(None, True), ("all", False)])
def test_library_entry_points_run_with_one_blas_thread(env, expect_inside_one):
    """In a fresh process (the suite itself runs under the limit): inside the library's limit
    one BLAS thread, restored on leaving; GEARBOX_BLAS_THREADS=all leaves the BLAS alone."""
    pytest.importorskip("threadpoolctl")
    import ast
    import os
    import subprocess
    import sys
    environment = {k: v for k, v in os.environ.items() if k != threads.ENVIRONMENT_VARIABLE}
    if env is not None:
        environment[threads.ENVIRONMENT_VARIABLE] = env
    out = subprocess.run([sys.executable, "-c", SCRIPT], env=environment, capture_output=True,
                         text=True, check=True).stdout.split("] [")
    before, inside, after = (ast.literal_eval(x.strip("[] \n").join("[]")) for x in out)
    assert after == before
    if expect_inside_one:
        assert inside and all(n == 1 for n in inside)
    else:
        assert inside == before
