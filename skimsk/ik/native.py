"""The marker least-squares terms of skimsk.ik (cost, gradient, Gauss-Newton matrix) as compiled C.

Per frame, for markers p_m(q) (m), targets x_m and weights w_m: cost = sum_m w_m |e_m|^2 with
e_m = p_m - x_m, half-gradient g = sum_m J_m' w_m e_m and H = sum_m w_m J_m' J_m, the quantities of
``lm._Problem.evaluate``. The expression is written once in CasADi SX (Andersson et al. 2019),
in the world frame as :mod:`skimsk.model.batch` (Featherstone 2008, ch. 4 and 6): forward
kinematics gives each dof's world motion axis S_k; g_k = S_k . (sum over the subtree of the
markers' wrenches [w e; p x w e]); H_kl = S_k' Ic_l S_l with Ic_l the spatial inertia, about the
world origin, of point masses w_m at the markers of the subtree of dof l's joint (the
composite-rigid-body algorithm on the marker-mass model of ``kinematics``). CasADi writes it as
straight-line C (``Function.generate``), ``gcc -O1`` compiles it with a loop over frames, and
``ctypes`` calls it (~2 us a call instead of ~40 us through ``casadi.external``). The same library
holds the Levenberg-Marquardt step of ``lm._Problem.step`` (damping, frozen dofs) solved by the
L'DL factorization that H's branch-induced sparsity allows without fill-in (Featherstone 2008,
sec. 6.5), in place of a dense LU per frame: the IK's results are those of the Pinocchio + numpy
path to rounding (tests/test_ik_native.py).

The joint placements, unaligned axes and marker offsets are an input (``parameters``), not
constants of the code: one library serves every model of the same structure (joint tree, joint
kinds, which placements rotate, markers' bodies), e.g. every scaling of a subject. Libraries are
cached in ``$SKIMSK_CACHE/cas`` (default ``~/.cache/skimsk/cas``, as ``skimsk.cas.codegen``) under
a hash of that structure; a cache hit imports neither casadi nor the compiler. Without a C
compiler, for joints that :mod:`skimsk.model.batch` does not handle, or with
``SKIMSK_IK_NATIVE=0``, ``terms`` returns None and skimsk.ik evaluates the same terms with
Pinocchio and numpy.
"""
from __future__ import annotations

import ctypes
import functools
import hashlib
import json
import os
import shutil
import subprocess
import tempfile
import warnings
from importlib import metadata
from pathlib import Path

import numpy as np

FLAGS = ("-O1", "-fPIC", "-shared")   # -O2/-O3 gave no faster code here, twice the compile time
_LOADED: dict[str, "MarkerTerms"] = {}      # library key -> loaded library (per process)
_FAILED: set[str] = set()                   # keys whose build failed in this process


def _cache_dir() -> Path:
    """``skimsk.cas.codegen.cache_dir()``, without importing casadi."""
    root = os.environ.get("SKIMSK_CACHE") or Path.home() / ".cache" / "skimsk"
    return Path(root) / "cas"


def structure(bm, marker_joints) -> dict:
    """What the compiled code depends on: per joint its parent and elementary dofs (kind, aligned
    axis or "unaligned", whether a constant rotation / translation precedes it), the markers'
    joints. Equal structures share one library."""
    joints = []
    for i, dofs in bm.plan:
        joints.append([bm.parents[i], [[d.kind, d.i, list(al) if al is not None else "unaligned",
                                         d.R0 is not None, d.p0 is not None] for d, al in dofs]])
    return {"nv": bm.nv, "joints": joints, "markers": [int(j) for j in marker_joints]}


def parameters(bm, offsets_m: np.ndarray) -> np.ndarray:
    """The numeric input of the compiled terms, in the order the code reads it: for each dof its
    constant translation (3, m) and rotation (9, column-major) when present, its unit axis (3)
    when unaligned; then the marker offsets in their joints' frames (3 per marker, m)."""
    out = []
    for _, dofs in bm.plan:
        for d, al in dofs:
            if d.p0 is not None:
                out.append(np.asarray(d.p0, float).ravel())
            if d.R0 is not None:
                out.append(np.asarray(d.R0, float).ravel(order="F"))
            if al is None:
                out.append(np.asarray(d.axis, float).ravel())
    out.append(np.asarray(offsets_m, float).ravel())
    return np.ascontiguousarray(np.concatenate(out))


def dof_parents(bm) -> list[int]:
    """For each dof the dof before it on its chain (-1 for the first dof of a chain); dofs are
    numbered so that dof_parents[k] < k."""
    out = []
    for k in range(bm.nv):
        nz = np.flatnonzero(bm.before[k])
        out.append(int(nz.max()) if nz.size else -1)
        if out[-1] >= k:
            raise ValueError("dofs not in tree order")
    return out


@functools.lru_cache(maxsize=None)
def _static_ident() -> tuple[str, str]:
    """(hash of this module's source, CasADi's version): what every key shares."""
    try:
        ver = metadata.version("casadi")
    except metadata.PackageNotFoundError:
        ver = "none"
    return hashlib.sha256(Path(__file__).read_bytes()).hexdigest(), ver


def _key(struct: dict, cc: str) -> str:
    src, ver = _static_ident()
    ident = json.dumps({"structure": struct, "source": src, "casadi": ver, "cc": cc,
                        "flags": list(FLAGS)}, sort_keys=True)
    return "ik_marker_terms_" + hashlib.sha256(ident.encode()).hexdigest()[:32]


class MarkerTerms:
    """A loaded library: the terms (cost, g, H) of frames and the LM step, at the parameters
    given to :meth:`bind`."""

    def __init__(self, path: Path, name: str, nv: int, M: int, npar: int):
        self.path, self.nv, self.M, self.npar = path, nv, M, npar
        self._lib = ctypes.CDLL(str(path))
        fn = getattr(self._lib, name + "_batch")
        fn.argtypes = [ctypes.c_longlong] + [ctypes.c_void_p] * 7
        fn.restype = ctypes.c_int
        self._fn = fn
        st = getattr(self._lib, name + "_step")
        st.argtypes = [ctypes.c_longlong] + [ctypes.c_void_p] * 6
        st.restype = None
        self._step = st

    def bind(self, par: np.ndarray) -> "BoundTerms":
        par = np.ascontiguousarray(par, dtype=float)
        if par.shape != (self.npar,):
            raise ValueError(f"{self.path.name}: {par.size} parameters given, the code reads {self.npar}")
        return BoundTerms(self, par)


class BoundTerms:
    """:class:`MarkerTerms` at one model's parameters (with one frame's scratch buffers)."""

    def __init__(self, lib: MarkerTerms, par: np.ndarray):
        self.lib, self.par = lib, par
        self._fn, self._p = lib._fn, par.ctypes.data
        nv = self.nv = lib.nv

        def buf(*shape, dtype=float):
            a = np.empty(shape, dtype=dtype)
            return a, a.ctypes.data
        (self._q1, self._qa), (self._c1, ca_), (self._g1, ga), (self._H1, Ha) = (
            buf(nv), buf(1), buf(nv), buf(nv, nv))
        self._o1 = (ca_, ga, Ha)
        (self._A1, Aa), (self._b1, ba), (self._lam1, la) = buf(nv, nv), buf(nv), buf(1)
        (self._fz1, self._fza), (self._dq1, da), (self._i1, ia) = (
            buf(nv, dtype=np.uint8), buf(nv), buf(1, dtype=np.intc))
        self._st1, self._st1o = (Aa, ba, la), (da, ia)

    def __call__(self, Q, X, W):
        """cost (T,), half-gradient (T, nv), Gauss-Newton matrix (T, nv, nv) of the
        configurations Q (T, nv), targets X (T, M, 3) m and weights W (T, M)."""
        Q = np.ascontiguousarray(Q, dtype=float)
        X = np.ascontiguousarray(X, dtype=float)
        W = np.ascontiguousarray(W, dtype=float)
        T, nv = Q.shape[0], self.nv
        if X.shape != (T, self.lib.M, 3) or W.shape != (T, self.lib.M) or Q.shape[1] != nv:
            raise ValueError(f"shapes Q {Q.shape}, X {X.shape}, W {W.shape} do not fit "
                             f"{self.lib.M} markers, {nv} dofs")
        cost, g, H = np.empty(T), np.empty((T, nv)), np.empty((T, nv, nv))
        if self._fn(T, Q.ctypes.data, X.ctypes.data, W.ctypes.data, self._p, cost.ctypes.data,
                    g.ctypes.data, H.ctypes.data):
            raise RuntimeError(f"{self.lib.path}: evaluation failed")
        return cost, g, H

    def frame(self, x, w):
        """One frame's targets x (M, 3) m and weights w (M,), ready for :meth:`one`."""
        x = np.ascontiguousarray(x, dtype=float)
        w = np.ascontiguousarray(w, dtype=float)
        if x.shape != (self.lib.M, 3) or w.shape != (self.lib.M,):
            raise ValueError(f"shapes x {x.shape}, w {w.shape} do not fit {self.lib.M} markers")
        return x, w, x.ctypes.data, w.ctypes.data

    def one(self, q, fr):
        """cost, g (nv,), H (nv, nv) (new arrays) of one configuration q (nv,) and the frame
        ``fr`` of :meth:`frame`."""
        np.copyto(self._q1, q)
        if self._fn(1, self._qa, fr[2], fr[3], self._p, *self._o1):
            raise RuntimeError(f"{self.lib.path}: evaluation failed")
        return float(self._c1[0]), self._g1.copy(), self._H1.copy()

    def step(self, H: np.ndarray, g: np.ndarray, lam: np.ndarray, frozen: np.ndarray | None = None):
        """``lm._Problem.step``'s damped, projected systems of T frames, solved: dq (T, nv) and
        info (T,) (nonzero: a zero pivot, that frame's dq not computed). H (T, nv, nv), g (T, nv),
        lam (T,), frozen (T, nv) bool or None."""
        H = np.ascontiguousarray(H, dtype=float)
        g = np.ascontiguousarray(g, dtype=float)
        lam = np.ascontiguousarray(lam, dtype=float)
        if H.shape != (g.shape[0], self.nv, self.nv) or g.shape != (lam.shape[0], self.nv):
            raise ValueError(f"shapes H {H.shape}, g {g.shape}, lam {lam.shape} do not fit {self.nv} dofs")
        fz = None if frozen is None else np.ascontiguousarray(frozen, dtype=np.uint8)
        if fz is not None and fz.shape != g.shape:
            raise ValueError(f"frozen {fz.shape} does not fit g {g.shape}")
        dq, info = np.empty(g.shape), np.empty(g.shape[0], dtype=np.intc)
        self.lib._step(g.shape[0], H.ctypes.data, g.ctypes.data, lam.ctypes.data,
                       None if fz is None else fz.ctypes.data, dq.ctypes.data, info.ctypes.data)
        return dq, info

    def step1(self, H: np.ndarray, g: np.ndarray, lam: float, frozen: np.ndarray | None = None):
        """:meth:`step` of one frame: dq (nv,) (a new array), or None on a zero pivot."""
        np.copyto(self._A1, H)
        np.copyto(self._b1, g)
        self._lam1[0] = lam
        fz = None
        if frozen is not None:
            np.copyto(self._fz1, frozen)
            fz = self._fza
        self.lib._step(1, *self._st1, fz, *self._st1o)
        return None if self._i1[0] else self._dq1.copy()


def terms(bm, marker_joints, offsets_m) -> BoundTerms | None:
    """The compiled terms of the BatchModel ``bm`` and markers on joints ``marker_joints`` at
    offsets ``offsets_m`` (M, 3) m, built on first use (a few seconds, then cached on disk); None
    when unavailable (see the module docstring; a failed build also warns once)."""
    if os.environ.get("SKIMSK_IK_NATIVE", "1") == "0" or not bm.ok:
        return None
    cc = os.environ.get("CC") or shutil.which("gcc") or shutil.which("cc")
    if not cc or not shutil.which(cc):
        return None
    struct = structure(bm, marker_joints)
    key = _key(struct, shutil.which(cc))
    if key in _FAILED:
        return None
    par = parameters(bm, offsets_m)
    lib = _LOADED.get(key)
    if lib is None:
        so = _cache_dir() / f"{key}.so"
        try:
            try:
                lib = MarkerTerms(so, key, bm.nv, len(marker_joints), par.size)
            except (OSError, AttributeError):        # absent (or unreadable): build it
                _build(bm, marker_joints, so, key, shutil.which(cc))
                lib = MarkerTerms(so, key, bm.nv, len(marker_joints), par.size)
        except (OSError, RuntimeError, AttributeError, ValueError, ImportError) as e:
            _FAILED.add(key)
            warnings.warn(f"compiling the IK marker terms failed, using Pinocchio + numpy (same "
                          f"results, slower): {e}", RuntimeWarning, stacklevel=2)
            return None
        _LOADED[key] = lib
    return lib.bind(par)


# ------------------------------------------------------------------------------ the expression
def _expression(bm, marker_joints, name: str = "terms"):
    """CasADi Function (q, x, w, par) -> (cost, g, H) of the module docstring."""
    import casadi as ca

    nv, M = bm.nv, len(marker_joints)
    npar = sum((3 if d.p0 is not None else 0) + (9 if d.R0 is not None else 0) + (3 if al is None else 0)
               for _, dofs in bm.plan for d, al in dofs) + 3 * M
    q, x, w, par = (ca.SX.sym("q", nv), ca.SX.sym("x", 3 * M), ca.SX.sym("w", M),
                    ca.SX.sym("par", npar))
    k_par = 0

    def take(n):
        nonlocal k_par
        v = par[k_par:k_par + n]
        k_par += n
        return v

    J = bm.njoints
    R = [ca.SX.eye(3)] + [None] * (J - 1)
    p = [ca.SX.zeros(3, 1)] + [None] * (J - 1)
    S = [None] * nv
    for i, dofs in bm.plan:
        Ri, pi = R[bm.parents[i]], p[bm.parents[i]]
        for d, al in dofs:
            if d.p0 is not None:
                pi = pi + ca.mtimes(Ri, take(3))
            if d.R0 is not None:
                Ri = ca.mtimes(Ri, ca.reshape(take(9), 3, 3))
            axis = None
            if al is None:
                axis = take(3)
                u = ca.mtimes(Ri, axis)
            else:
                u = Ri[:, al[0]] if al[1] > 0 else -Ri[:, al[0]]
            k = d.i
            if d.kind == "R":
                S[k] = ca.vertcat(_cross(pi, u), u)
                c, s = ca.cos(q[k]), ca.sin(q[k])
                if al is not None:
                    a, b = {0: (1, 2), 1: (2, 0), 2: (0, 1)}[al[0]]
                    s = s if al[1] > 0 else -s
                    cols = [Ri[:, 0], Ri[:, 1], Ri[:, 2]]
                    ca_, cb = cols[a], cols[b]
                    cols[a], cols[b] = c * ca_ + s * cb, c * cb - s * ca_
                    Ri = ca.horzcat(*cols)
                else:
                    K = ca.vertcat(ca.horzcat(0, -axis[2], axis[1]), ca.horzcat(axis[2], 0, -axis[0]),
                                   ca.horzcat(-axis[1], axis[0], 0))
                    Ri = ca.mtimes(Ri, ca.SX.eye(3) + s * K + (1 - c) * ca.mtimes(K, K))
            else:
                S[k] = ca.vertcat(u, ca.SX.zeros(3, 1))
                pi = pi + u * q[k]
        R[i], p[i] = Ri, pi
    # markers: cost, wrenches and point-mass inertias per joint
    zero6 = ca.SX.zeros(6, 1)
    F = [zero6 for _ in range(J)]
    mass = [0] * J
    first = [ca.SX.zeros(3, 1) for _ in range(J)]
    second = [ca.SX.zeros(6, 1) for _ in range(J)]    # sum w p p': xx, xy, xz, yy, yz, zz
    cost = 0
    for m, j in enumerate(marker_joints):
        pm = ca.mtimes(R[j], take(3)) + p[j]
        e = pm - x[3 * m:3 * m + 3]
        f = w[m] * e
        cost = cost + ca.dot(f, e)
        F[j] = F[j] + ca.vertcat(f, _cross(pm, f))
        mass[j] = mass[j] + w[m]
        wp = w[m] * pm
        first[j] = first[j] + wp
        second[j] = second[j] + ca.vertcat(wp[0] * pm[0], wp[0] * pm[1], wp[0] * pm[2],
                                           wp[1] * pm[1], wp[1] * pm[2], wp[2] * pm[2])
    assert k_par == npar
    for i in range(J - 1, 1, -1):                       # subtree sums (children have larger ids)
        par_i = bm.parents[i]
        F[par_i] = F[par_i] + F[i]
        mass[par_i] = mass[par_i] + mass[i]
        first[par_i] = first[par_i] + first[i]
        second[par_i] = second[par_i] + second[i]
    g = ca.vertcat(*[ca.dot(S[k], F[int(bm.dof_joint[k])]) for k in range(nv)])
    H = ca.SX.zeros(nv, nv)
    for l_ in range(nv):
        j = int(bm.dof_joint[l_])
        v, om = S[l_][:3], S[l_][3:]
        c, P2 = first[j], second[j]
        tr = P2[0] + P2[3] + P2[5]                     # K om = (tr P2 - P2) om, K about the origin
        Kom = ca.vertcat(tr * om[0] - (P2[0] * om[0] + P2[1] * om[1] + P2[2] * om[2]),
                         tr * om[1] - (P2[1] * om[0] + P2[3] * om[1] + P2[4] * om[2]),
                         tr * om[2] - (P2[2] * om[0] + P2[4] * om[1] + P2[5] * om[2]))
        Fl = ca.vertcat(mass[j] * v - _cross(c, om), _cross(c, v) + Kom)
        for k in np.flatnonzero(bm.support[j]):
            if k > l_:
                continue
            h = ca.dot(S[int(k)], Fl)
            H[int(k), l_] = h
            H[l_, int(k)] = h
    return ca.Function(name, [q, x, w, par], [cost, g, ca.densify(H)],
                       ["q", "x", "w", "par"], ["cost", "g", "H"]), npar


def _cross(a, b):
    import casadi as ca
    return ca.vertcat(a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


_DRIVER = """
/* skimsk: the function over n frames (frames contiguous, par shared) */
CASADI_SYMBOL_EXPORT int {name}_batch(long long n, const double* q, const double* x, const double* w,
                                      const double* par, double* cost, double* g, double* H) {{
  const casadi_real* arg[{sz_arg}];
  casadi_real* res[{sz_res}];
  casadi_int iw[{sz_iw} + 1];
  casadi_real work[{sz_w} + 1];
  long long k;
  for (k = 0; k < n; ++k) {{
    arg[0] = q + k * {nv}; arg[1] = x + k * {nx}; arg[2] = w + k * {M}; arg[3] = par;
    res[0] = cost + k; res[1] = g + k * {nv}; res[2] = H + k * {nvnv};
    if ({name}(arg, res, iw, work, 0)) return 1;
  }}
  return 0;
}}

/* skimsk: H y = b solved in place (H nv x nv row-major, overwritten by its factors; b in y,
   overwritten by the solution), H symmetric with the branch-induced sparsity of a joint-space
   inertia matrix (H_ij = 0 unless dof i is dof j's ancestor or descendant): the L'DL factorization
   from the leaves to the root, no fill-in (Featherstone 2008, sec. 6.5, table 6.3: "LTDL");
   parent[k] is the dof before dof k on its chain (-1 at the root). Returns j + 1 when the pivot
   of dof j is zero, else 0. */
static const int {name}_parent[{nv}] = {{{parents}}};

static int {name}_ltdl(double* H, double* y) {{
  const int m = {nv};
  const int* lam = {name}_parent;
  int i, j, k;
  for (k = m - 1; k >= 0; --k) {{
    const double d = H[k * m + k];
    if (d == 0.0) return k + 1;
    for (i = lam[k]; i >= 0; i = lam[i]) {{
      const double a = H[k * m + i] / d;
      for (j = i; j >= 0; j = lam[j]) H[i * m + j] -= a * H[k * m + j];
      H[k * m + i] = a;
    }}
  }}
  for (k = m - 1; k >= 0; --k)                       /* y = L'^-1 b */
    for (i = lam[k]; i >= 0; i = lam[i]) y[i] -= H[k * m + i] * y[k];
  for (k = 0; k < m; ++k) y[k] /= H[k * m + k];       /* D^-1 */
  for (k = 0; k < m; ++k)                             /* x = L^-1 y */
    for (i = lam[k]; i >= 0; i = lam[i]) y[k] -= H[k * m + i] * y[i];
  return 0;
}}

/* skimsk: lm._Problem.step's damped, projected Gauss-Newton system of n frames, solved:
   (H + lam (diag H + 1e-9)) dq = -g, then the rows and columns of the frozen dofs (frozen[k] != 0,
   frozen may be NULL) replaced by the unit ones and their right-hand side by 0. H (n, nv, nv) and
   g (n, nv) are not modified; dq (n, nv) out; info[k] is j + 1 when the pivot of dof j is zero, else 0. */
CASADI_SYMBOL_EXPORT void {name}_step(long long n, const double* H, const double* g, const double* lam,
                                     const unsigned char* frozen, double* dq, int* info) {{
  const int m = {nv};
  double A[{nvnv}];
  long long f;
  int i, j;
  for (f = 0; f < n; ++f) {{
    const double* Hf = H + f * {nvnv};
    double* y = dq + f * m;
    const double l = lam[f];
    for (i = 0; i < m * m; ++i) A[i] = Hf[i];
    for (i = 0; i < m; ++i) {{
      A[i * m + i] += l * (A[i * m + i] + 1e-9);
      y[i] = -g[f * m + i];
    }}
    if (frozen) {{
      const unsigned char* fr = frozen + f * m;
      for (i = 0; i < m; ++i) if (fr[i]) for (j = 0; j < m; ++j) A[i * m + j] = A[j * m + i] = 0.0;
      for (i = 0; i < m; ++i) if (fr[i]) {{ A[i * m + i] = 1.0; y[i] = 0.0; }}
    }}
    info[f] = {name}_ltdl(A, y);
  }}
}}
"""


def _build(bm, marker_joints, so: Path, key: str, cc: str) -> None:
    """Generate the C of the expression plus the frame loop, compile it to ``so`` (atomically)."""
    import casadi as ca

    fn, _ = _expression(bm, marker_joints, key)
    so.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=so.parent) as tmp:
        cg = ca.CodeGenerator(f"{key}.c", {"with_header": False})
        cg.add(fn)
        cg.generate(tmp + os.sep)
        c_file = Path(tmp) / f"{key}.c"
        M = len(marker_joints)
        with open(c_file, "a") as fh:
            fh.write(_DRIVER.format(name=key, sz_arg=fn.sz_arg(), sz_res=fn.sz_res(), sz_iw=fn.sz_iw(),
                                    sz_w=fn.sz_w(), nv=bm.nv, nx=3 * M, M=M, nvnv=bm.nv * bm.nv,
                                    parents=", ".join(str(k) for k in dof_parents(bm))))
        out = Path(tmp) / f"{key}.so"
        r = subprocess.run([cc, *FLAGS, str(c_file), "-o", str(out), "-lm"], capture_output=True, text=True)
        if r.returncode != 0:
            raise RuntimeError(f"{cc} failed on {c_file.name}:\n{r.stderr[-2000:]}")
        os.replace(out, so)
