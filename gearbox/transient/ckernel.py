"""The compiled kernel of the stepper method "fast": build, cache, load (``stepper_kernel.c``).

The sequential part of the exponential collocation (per sub-step: mesh functions at the nodes,
the low-rank stage solve, the sub-step map) is one C function over many sub-steps and
communication steps, :func:`load` compiles it at first use with the system C compiler (``$CC``
or ``cc``; -O2, no -ffast-math and no contraction into fused multiply-adds, so that the bits
depend on the source and the platform only) and loads it with ctypes. No Python dependency.

The shared library is kept in a per-user cache folder, named by the hash of the source and the
platform, so each version compiles once: ``$GEARBOX_KERNEL_CACHE``, else
``$XDG_CACHE_HOME/gearbox`` or ``~/.cache/gearbox``, else (not writable) a folder of the
temporary directory. It is written under a temporary name and renamed into place, so two
processes compiling at once both end with a whole library.

:func:`load` returns None with a one-line reason (:func:`failure`) when there is no compiler
or the build fails; the stepper then uses its numpy path (``kernel = "auto"``) or reports the
reason (``kernel = "c"``).
"""
from __future__ import annotations

import ctypes
import hashlib
import math
import os
import platform
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

SOURCE = Path(__file__).with_name("stepper_kernel.c")
VERSION = 2                      # GBX_VERSION of the source
ENV_CACHE = "GEARBOX_KERNEL_CACHE"
ENV_KERNEL = "GEARBOX_KERNEL"    # "c" or "numpy": what the stepper option kernel = "auto" uses
FLAGS = ["-O2", "-std=c99", "-ffp-contract=off", "-fno-fast-math", "-shared", "-fPIC"]

_loaded: dict = {}               # compiler -> (library or None, reason)
_frombuffer = np.frombuffer      # bound once: the one-interval call is on the FMU hot path


def cache_folders() -> list[Path]:
    """Candidate folders for the compiled library, in order of preference."""
    env = os.environ.get(ENV_CACHE)
    if env:
        return [Path(env)]
    folders = []
    xdg = os.environ.get("XDG_CACHE_HOME")
    try:
        # a host process (an FMU's) may run without HOME: then the user database, else skip
        folders.append((Path(xdg) if xdg else Path.home() / ".cache") / "gearbox")
    except (RuntimeError, KeyError, OSError):
        pass
    uid = os.getuid() if hasattr(os, "getuid") else "user"
    return folders + [Path(tempfile.gettempdir()) / f"gearbox-{uid}"]


def library_name(source: bytes, compiler: str) -> str:
    """File name of the library built from ``source``: keyed by the source, the flags, the
    compiler's name and the platform (machine, OS, Python's platform tag)."""
    key = hashlib.sha256(source + "\0".join([compiler, *FLAGS, platform.machine(),
                                             sys.platform]).encode()).hexdigest()[:20]
    return f"stepper_kernel-{VERSION}-{platform.machine()}-{key}.so"


def _compile(source: bytes, compiler: str) -> tuple[Path | None, str]:
    name = library_name(source, compiler)
    reasons = []
    for folder in cache_folders():
        target = folder / name
        if target.is_file():
            return target, ""
        try:
            folder.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(prefix=".build-", suffix=".so", dir=folder)
            os.close(fd)
        except OSError as exc:
            reasons.append(f"cache folder {folder} not writable ({exc.strerror or exc})")
            continue
        try:
            cmd = [compiler, *FLAGS, "-o", tmp, str(SOURCE), "-lm"]
            try:
                done = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
            except (OSError, subprocess.SubprocessError) as exc:
                return None, f"C compiler {compiler!r} could not run ({exc})"
            if done.returncode != 0:
                lines = (done.stderr.strip() or "no message").splitlines()
                return None, f"{compiler} failed on {SOURCE.name}: {lines[-1][:200]}"
            os.chmod(tmp, 0o755)
            os.replace(tmp, target)          # atomic: a reader sees no half-written file
            return target, ""
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)
    return None, "; ".join(reasons) or "no cache folder"


def load():
    """The kernel library (ctypes.CDLL), or None when it cannot be built (see :func:`failure`)."""
    compiler = os.environ.get("CC") or "cc"
    key = (compiler, os.environ.get(ENV_CACHE), os.environ.get("XDG_CACHE_HOME"))
    if key in _loaded:
        return _loaded[key][0]
    lib, reason = None, ""
    try:
        source = SOURCE.read_bytes()
    except OSError as exc:
        source, reason = None, f"kernel source {SOURCE} not readable ({exc.strerror or exc})"
    if source is not None:
        if shutil.which(compiler) is None:
            reason = f"C compiler {compiler!r} not found (install gcc, or set CC)"
        else:
            path, reason = _compile(source, compiler)
            if path is not None:
                try:
                    lib = ctypes.CDLL(str(path))
                    if lib.gbx_version() != VERSION:
                        lib, reason = None, f"{path} is of another kernel version"
                except OSError as exc:
                    lib, reason = None, f"cannot load {path} ({exc})"
    if lib is not None:
        vp, lp = ctypes.c_void_p, ctypes.c_long
        lib.gbx_advance.restype = lp
        lib.gbx_advance.argtypes = [vp, vp, lp] + [vp] * 10
        lib.gbx_step.restype = lp
        lib.gbx_step.argtypes = [vp, vp]
        lib.gbx_values.restype = None
        lib.gbx_values.argtypes = [vp, lp, vp, vp]
        lib.gbx_work_size.restype = lp
        lib.gbx_work_size.argtypes = [vp]
        lib.gbx_mesh_w.restype = None
        lib.gbx_mesh_w.argtypes = [vp, lp, vp, vp]
        for name, args in (("gbx_lane_step", [vp, ctypes.c_double, ctypes.c_double]),
                           ("gbx_lane_get", [vp, vp, ctypes.c_size_t, vp]),
                           ("gbx_lane_set", [vp, vp, ctypes.c_size_t, vp]),
                           ("gbx_lane_version", []),
                           ("gbx_lane_take", [vp, vp, lp])):
            getattr(lib, name).restype = lp
            getattr(lib, name).argtypes = args
    _loaded[key] = (lib, reason)
    return lib


def failure() -> str:
    """Why the last :func:`load` gave None ("" when it loaded)."""
    compiler = os.environ.get("CC") or "cc"
    key = (compiler, os.environ.get(ENV_CACHE), os.environ.get("XDG_CACHE_HOME"))
    return _loaded.get(key, (None, "not loaded yet"))[1]


class _Model(ctypes.Structure):
    _fields_ = ([(n, ctypes.c_int) for n in ("n2", "r", "s", "g", "n_mesh", "kind", "n_ord",
                                             "n_col", "direct", "L", "n_giant")]
                + [("period", ctypes.c_double), ("inv_lcm", ctypes.c_double)]
                + [(n, ctypes.c_void_p) for n in ("E", "H", "Ht", "CzE", "G", "Gt", "Cz",
                                                  "nodes", "means", "K", "orders", "q_idx",
                                                  "r_idx", "P", "work", "W")])


def harmonic_source(table, meshes) -> dict:
    """What the kernel evaluates the mesh functions from: the dense table of
    :class:`~gearbox.transient.integrators.CoefficientTable` (kind 0), or each mesh's contact
    length Gamma, load offset h and STE (kind 1, a0 a1 a2 formed at the node, eq. 15) when
    every mesh carries them (``MeshTerm.sources``) and they are fewer terms: a2 = K (Gamma h^2
    + Gamma^3 / 12) as a series has about three times the orders of Gamma (thousands for
    configuration 1, case IV), the three factors tens each.

    Returns {"kind", "orders" (int64), "lcm", "P" (n_ord, n_col) complex, "K" (n_mesh,)}.
    """
    dense = {"kind": 0, "orders": table._orders, "lcm": table._lcm, "P": table._P,
             "K": np.zeros(max(1, table.n_mesh))}
    sources = [getattr(m, "sources", None) for m in meshes]
    if not meshes or any(s is None for s in sources):
        return dense
    series = [f for (_, G, h), m in zip(sources, meshes) for f in (G, h, m.ste)]
    lcm = math.lcm(table._lcm, *[s.period_revs for s in series])
    orders = np.array(sorted({int(k) * (lcm // s.period_revs) for s in series
                              for k in s.orders}), dtype=np.int64)
    if orders.size * 3 >= table._orders.size * 6:      # the dense table is no more work
        return dense
    # a0, a1, a2 may have been replaced after the mesh was built (dataclasses.replace keeps
    # the sources): use the sources only where they still give the table's functions
    theta = np.linspace(0.0, table.period_rad, 13)[:-1] + 0.123
    ref = table.values(theta)
    K = np.array([float(s[0]) for s in sources])
    G, h = (np.stack([s[i](theta) for s in sources], axis=-1) for i in (1, 2))
    pointwise = np.stack([K * G, K * G * h, K * (G * h * h + G ** 3 / 12.0)], axis=-1)
    scale = np.abs(ref[..., :3]).max(axis=0) + 1e-300
    if not np.all(np.abs(pointwise - ref[..., :3]) <= 1e-9 * scale):
        return dense
    col = {int(k): i for i, k in enumerate(orders)}
    P = np.zeros((orders.size, len(series)), dtype=complex)
    for j, s in enumerate(series):
        for k, c in zip(s.orders, s.coefficients):
            P[col[int(k) * (lcm // s.period_revs)], j] += (1.0 if k == 0 else 2.0) * c
    return {"kind": 1, "orders": orders, "lcm": lcm, "P": P, "K": K}


class MeshRows:
    """[W q; W q'] of states in the kernel's order of summation (:c:func:`gbx_mesh_w`), for
    the outputs of a kernel run wherever they are formed, so that they agree bit for bit."""

    def __init__(self, lib, W: np.ndarray, n2: int):
        self.lib = lib
        self._W = np.ascontiguousarray(W, dtype=float)
        self.n2, self.rows = n2, 2 * self._W.shape[0]
        m = self.struct = _Model()
        m.n2, m.r, m.W = n2, self._W.shape[0], self._W.ctypes.data
        self.ptr = ctypes.addressof(m)

    def __call__(self, x) -> np.ndarray:
        """x (..., n2) -> (..., 2 r), a new array."""
        xs = np.ascontiguousarray(x, dtype=float)
        out = np.empty(xs.shape[:-1] + (self.rows,))
        self.lib.gbx_mesh_w(self.ptr, xs.size // self.n2, xs.ctypes.data, out.ctypes.data)
        return out


class KernelModel:
    """The kernel's view of one set of sub-step matrices: the C struct and the arrays it points
    to (kept alive here), plus preallocated buffers for the one-interval call."""

    def __init__(self, lib, mats, Cz, n_mesh: int, means: np.ndarray, nodes: np.ndarray,
                 source: dict, period_rad: float, W: np.ndarray):
        self.lib = lib
        c = lambda a, dt=np.float64: np.ascontiguousarray(a, dtype=dt)   # noqa: E731
        s = nodes.size
        orders = source["orders"]
        kmax = int(orders.max()) if orders.size else 0
        L = max(1, int(math.ceil(math.sqrt(kmax + 1))))
        direct = orders.size <= 2 * L
        P = c(source["P"], np.complex128)
        self._keep = arrays = {
            "E": c(mats.E), "H": c(mats.H), "Ht": c(mats.Ht), "CzE": c(mats.CzE),
            "G": c(mats.G), "Gt": c(mats.Gt), "Cz": c(Cz), "nodes": c(nodes),
            "means": c(means), "K": c(source["K"]), "orders": c(orders, np.float64),
            "q_idx": c(orders // L, np.int32), "r_idx": c(orders % L, np.int32),
            "P": P.view(np.float64), "W": c(W)}
        m = self.struct = _Model()
        m.n2, m.r, m.s, m.g, m.n_mesh = mats.E.shape[0], 2 * n_mesh, s, mats.Ht.shape[1], n_mesh
        m.kind, m.n_ord, m.n_col = source["kind"], orders.size, P.shape[1]
        m.direct, m.L, m.n_giant = int(direct), L, kmax // L + 1
        m.period, m.inv_lcm = float(period_rad), 1.0 / source["lcm"]
        for name, a in arrays.items():
            setattr(m, name, a.ctypes.data)
        self.work = np.zeros(int(lib.gbx_work_size(ctypes.byref(m))))
        m.work = self.work.ctypes.data
        self.ptr = ctypes.addressof(m)
        self.n2, self.n_mesh, self.g = m.n2, n_mesh, m.g
        # the one-interval call (gbx_step):
        #   [theta0, a, c, hn, n_sub, mode, ste, torque, x, vals, w]
        # one buffer seen both as a ctypes array (scalar stores ~10x cheaper than numpy's) and
        # as a numpy array (the vector stores)
        self.io_size = size = 6 + n_mesh + m.g + m.n2 + 10 * n_mesh
        self._cio = (ctypes.c_double * size)()
        self._io = np.ctypeslib.as_array(self._cio)
        self._i_x = 6 + n_mesh + m.g
        self._i_vals = self._i_x + m.n2
        self._i_w = self._i_vals + 6 * n_mesh
        self._step = lib.gbx_step
        self._io_ptr = ctypes.addressof(self._cio)
        self._held = (None, None)      # the (ste, torque) arrays in the buffer
        self._last_x = None            # the state the last call left in the buffer

    def advance(self, x, theta0, a, c, hn, n_sub, ste, torque, mode) -> tuple:
        """One interval of ``n_sub`` sub-steps from x; (new x, mesh functions at the last node
        as a tuple, [W q; W q'] of the new x as a read-only array, ok). ``ste`` and ``torque``
        are read-only arrays (the stepper's checked inputs, never changed in place): the same
        objects as last time are not copied again."""
        io, cio, i, j, k = self._io, self._cio, self._i_x, self._i_vals, self._i_w
        cio[0] = theta0
        cio[1] = a
        cio[2] = c
        cio[3] = hn
        cio[4] = n_sub
        cio[5] = mode
        held = self._held
        if held[0] is not ste or held[1] is not torque or ste.flags.writeable \
                or torque.flags.writeable:
            io[6:6 + self.n_mesh] = ste
            io[6 + self.n_mesh:i] = torque
            self._held = (ste, torque)
        if x is not self._last_x:
            io[i:j] = x
        ok = self._step(self.ptr, self._io_ptr)
        # the new x read-only from its bytes (cheaper than a copy made read-only afterwards),
        # and immutable: bytes cannot be written, so while the next call starts from it, the
        # buffer (written by this call only) holds it already
        x = self._last_x = _frombuffer(io[i:j].tobytes())
        return x, tuple(io[j:k].tolist()), _frombuffer(io[k:].tobytes()), ok == 1

    def advance_many(self, x, theta0, a, c, hn, n_sub, ste, torque, mode):
        """Many intervals in one call (arrays of length k; ste (k, n_mesh), torque (k, g)).

        Returns (states (k, n2), mesh values (k, n_mesh, 6), intervals completed)."""
        k = len(theta0)
        xb = np.array(x, dtype=float)
        d = lambda v, dt=np.float64: np.ascontiguousarray(v, dtype=dt)   # noqa: E731
        arr = [d(theta0), d(a), d(c), d(hn), d(n_sub, np.int64), d(ste), d(torque),
               d(mode, np.int32)]
        xs = np.empty((k, self.n2))
        vals = np.empty((k, self.n_mesh, 6))
        done = self.lib.gbx_advance(self.ptr, xb.ctypes.data, k,
                                    *[v.ctypes.data for v in arr], xs.ctypes.data,
                                    vals.ctypes.data)
        return xs, vals, int(done)

    def values(self, theta) -> np.ndarray:
        """The mesh functions at the angles ``theta`` [rad], shape theta.shape + (n_mesh, 6)."""
        th = np.ascontiguousarray(theta, dtype=float)
        out = np.empty(th.shape + (self.n_mesh, 6))
        self.lib.gbx_values(self.ptr, th.size, th.ctypes.data, out.ctypes.data)
        return out
