"""The version of gearbox (what logs, FMUs and ``--version`` record)."""
import functools

#: the single source of the package version: pyproject.toml reads it ([tool.setuptools.dynamic]),
#: so an installed package, a source tree and an FMU agree without a package-metadata lookup at
#: start-up (importlib.metadata costs a tenth of the CLI's start-up)
VERSION = "0.1.0"


@functools.lru_cache(maxsize=1)
def _numeric_platform() -> tuple:
    return tuple(sorted(_platform_fields().items()))


def numeric_platform() -> dict:
    """See :func:`_platform_fields` (cached: it does not change in a process)."""
    return dict(_numeric_platform())


def _platform_fields() -> dict:
    """What decides the last bits of a floating-point result here: the machine, Python, numpy
    and the CPU features numpy dispatches its kernels on (sin, cos, exp and the reductions have
    one code path per instruction set, so the same program differs in the last bits between an
    AVX2 and an AVX-512 machine). Logs record it; a replay is bit-identical where it matches
    (docs/logging.md, "Replay")."""
    import platform

    import numpy as np

    try:
        from numpy._core._multiarray_umath import __cpu_features__ as features
    except ImportError:                            # pragma: no cover - numpy < 2
        from numpy.core._multiarray_umath import __cpu_features__ as features
    blas = ""
    try:
        blas = str(np.show_config(mode="dicts")["Build Dependencies"]["blas"].get("version", ""))
    except Exception:                              # pragma: no cover - other numpy builds
        pass
    return {"machine": platform.machine(), "python": platform.python_version(),
            "numpy": np.__version__, "blas": blas,
            "cpu_features": " ".join(sorted(k for k, v in features.items() if v))}
