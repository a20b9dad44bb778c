"""The Levenberg-Marquardt engine of skimsk.ik, batched over frames.

Marquardt (1963) damping scaled by the Gauss-Newton diagonal; joint limits by Bertsekas' (1982)
projected-Newton rule (a dof at a bound whose gradient pushes outward is frozen for the step, the
step is projected onto the box). The Gauss-Newton Hessian of all markers comes from one CRBA per
frame on the marker-mass model (see ``kinematics``), or, where a C compiler is available, from
the compiled terms of ``native`` (the same quantities, ~10x faster).
"""
from __future__ import annotations

import numpy as np
import pinocchio as pin
from scipy.linalg.lapack import dgesv as _gesv

from .kinematics import batch_kinematics_crba, body_sum_matrix, marker_mass_model

BATCH_MIN_FRAMES = 64     # from this many frames the marker positions come from batched kinematics


class _Problem:
    """Scratch state of one model + marker set: bounds, task rows; batched over frames."""

    def __init__(self, model: pin.Model, mk, coords, settings, w: np.ndarray,
                 clamped: np.ndarray | None = None):
        self.model, self.data, self.mk = model, model.createData(), mk
        self.w = np.asarray(w, dtype=float)
        self.mh = marker_mass_model(model, mk, self.w)
        self.dh = self.mh.createData()
        self.A = body_sum_matrix(mk)
        self.Sb = mk.support[[int(np.flatnonzero(mk.inv == b)[0]) for b in range(len(mk.joints))]]
        nv = model.nv
        self.lo = np.array(model.lowerPositionLimit, dtype=float)
        self.hi = np.array(model.upperPositionLimit, dtype=float)
        self.euclid = model.nq == nv
        if not settings.respect_limits or not self.euclid:
            self.lo[:] = -np.inf
            self.hi[:] = np.inf
        if clamped is not None and self.euclid:       # OpenSim bounds only clamped coordinates
            self.lo[~clamped] = -np.inf
            self.hi[~clamped] = np.inf
        self.lo[self.lo < -1e10] = -np.inf
        self.hi[self.hi > 1e10] = np.inf
        self.bounded = bool(np.isfinite(self.lo).any() or np.isfinite(self.hi).any())
        self.task_idx = np.array([coords.index(c) for c in settings.coordinate_tasks], dtype=int)
        self.task_val = np.array([v[0] for v in settings.coordinate_tasks.values()], dtype=float)
        self.task_w = np.array([v[1] for v in settings.coordinate_tasks.values()], dtype=float)
        self.tol = settings.tolerance
        self.ftol = settings.cost_tolerance
        self.diag = np.arange(nv)
        from ..model.batch import batch_model
        self.bm = batch_model(model)
        self.mjoint = np.array([mk.joints[b] for b in mk.inv], dtype=int)   # marker -> joint
        from .native import terms
        self.native = terms(self.bm, self.mjoint, mk.offsets_m)             # None: numpy path

    def evaluate(self, Q, X, W):
        """Frames Q (T, nq): cost (T,), half-gradient J'W e (T, nv), Gauss-Newton Hessian
        J'WJ (T, nv, nv), from one crba per frame on the marker-mass model (see kinematics); for
        many frames the marker positions from the batched kinematics (:mod:`skimsk.model.batch`)
        instead of Pinocchio's per-joint placements; all from ``native`` when it is compiled."""
        cost, g, H = (self.native(Q, X, W) if self.native is not None
                      else self._marker_terms(Q, X, W))
        if self.task_idx.size:
            e = Q[:, self.task_idx] - self.task_val
            cost += (e * e) @ self.task_w
            g[:, self.task_idx] += self.task_w * e
            H[:, self.task_idx, self.task_idx] += self.task_w
        return cost, g, H

    def _marker_terms(self, Q, X, W):
        """The marker part of :meth:`evaluate` with Pinocchio and numpy."""
        if Q.shape[0] >= BATCH_MIN_FRAMES and self.bm.ok:
            P, J6, H = self._kinematics_batch(Q)
        else:
            P, J6, H = batch_kinematics_crba(self.mh, self.dh, self.mk, Q)
        E = P - X
        f = W[..., None] * E                                         # (T, M, 3)
        cost = (f * E).reshape(f.shape[0], -1).sum(axis=1)
        wr = np.empty(P.shape[:2] + (6,))                            # (T, M, 6) wrench about 0
        wr[..., :3] = f
        px, py, pz = P[..., 0], P[..., 1], P[..., 2]
        fx, fy, fz = f[..., 0], f[..., 1], f[..., 2]
        wr[..., 3] = py * fz - pz * fy
        wr[..., 4] = pz * fx - px * fz
        wr[..., 5] = px * fy - py * fx
        G = (self.A @ wr) @ J6                                       # (T, B, nv)
        g = np.einsum("tbk,bk->tk", G, self.Sb)
        dw = self.w[None, :] - W                                     # markers absent in a frame
        if dw.any():                                                 # (or weights rescaled)
            t_, m_ = np.nonzero(dw)
            dense = t_.size > 0.25 * dw.size
            if dense:                                                # all markers of all frames
                T, M = dw.shape
                t_, m_ = np.repeat(np.arange(T), M), np.tile(np.arange(M), T)
            p = P[t_, m_]
            B = np.zeros((t_.size, 3, 6))
            B[:, 0, 0] = B[:, 1, 1] = B[:, 2, 2] = 1.0
            B[:, 0, 4], B[:, 0, 5] = p[:, 2], -p[:, 1]
            B[:, 1, 3], B[:, 1, 5] = -p[:, 2], p[:, 0]
            B[:, 2, 3], B[:, 2, 4] = p[:, 1], -p[:, 0]
            Jm = (B @ J6[t_]) * self.mk.support[m_][:, None, :]
            if dense:                                                # H -= sum_m dw J_m' J_m
                nv = Jm.shape[-1]
                Jm = Jm.reshape(T, 3 * M, nv)
                H -= (Jm * np.repeat(dw, 3, axis=1)[:, :, None]).transpose(0, 2, 1) @ Jm
            else:
                np.add.at(H, t_, -dw[t_, m_][:, None, None] * (Jm.transpose(0, 2, 1) @ Jm))
        return cost, g, H

    def step(self, Q, g, H, lam):
        """Damped Gauss-Newton step of each frame, projected on the joint limits."""
        frozen = None
        if self.bounded:
            frozen = ((Q <= self.lo + 1e-12) & (g > 0)) | ((Q >= self.hi - 1e-12) & (g < 0))
            frozen = frozen if frozen.any() else None
        if self.native is not None:
            dq, info = self.native.step(H, g, lam, frozen)
            if info.any():                            # a zero pivot: LAPACK (raises if singular)
                k = np.flatnonzero(info)
                dq[k] = self._dq(g[k], H[k], lam[k], None if frozen is None else frozen[k])
        else:
            dq = self._dq(g, H, lam, frozen)
        if self.euclid:
            Qn = Q + dq
        else:
            Qn = np.array([pin.integrate(self.model, q, d) for q, d in zip(Q, dq)])
        if self.bounded:
            Qn = np.clip(Qn, self.lo, self.hi)
        return Qn

    def _dq(self, g, H, lam, frozen):
        """The steps of :meth:`step` with numpy / LAPACK."""
        i = self.diag
        A = H.copy()
        d = A.reshape(A.shape[0], -1)[:, ::A.shape[1] + 1]        # a view of the diagonals
        d += lam[:, None] * (d + 1e-9)
        b = -g
        if frozen is not None:
            f2 = frozen[:, :, None] | frozen[:, None, :]
            A[f2] = 0.0
            A[:, i, i] = np.where(frozen, 1.0, A[:, i, i])
            b = np.where(frozen, 0.0, b)
        return np.linalg.solve(A, b[..., None])[..., 0]

    def _dmax(self, Q, Qn):
        if self.euclid:
            return np.max(np.abs(Qn - Q), axis=1)
        return np.array([np.max(np.abs(pin.difference(self.model, a, b))) for a, b in zip(Q, Qn)])

    def _kinematics_batch(self, Q):
        """Marker positions (T, M, 3) from the batched kinematics; J6 (T, 6, nv) and the
        marker-mass matrix (T, nv, nv) from Pinocchio's crba per frame."""
        from ..model.batch import forward_kinematics
        T, nv = Q.shape[0], self.model.nv
        J6 = np.empty((T, 6, nv))
        H = np.empty((T, nv, nv))
        mh, dh, W = self.mh, self.dh, pin.Convention.WORLD
        for t in range(T):
            H[t] = pin.crba(mh, dh, Q[t], W)
            J6[t] = dh.J
        kin = forward_kinematics(self.bm, Q)
        Rm = kin.Rc[:, :, self.mjoint]                              # (3, 3, M, T)
        off = self.mk.offsets_m.T[:, :, None]                       # (3, M, 1)
        Pc = kin.pc[:, self.mjoint] + Rm[:, 0] * off[0] + Rm[:, 1] * off[1] + Rm[:, 2] * off[2]
        return Pc.transpose(2, 1, 0), J6, H

    def evaluate1(self, q, x, w):
        """:meth:`evaluate` of one frame q (nq,), x (M, 3), w (M,) with less numpy overhead:
        cost (float), half-gradient (nv,), Gauss-Newton Hessian (nv, nv)."""
        mk = self.mk
        H = pin.crba(self.mh, self.dh, q, pin.Convention.WORLD).copy()
        oMi = self.dh.oMi
        Hb = np.array([oMi[j].homogeneous for j in mk.joints])[mk.inv]
        P = (Hb[:, :3, :3] @ mk.offsets_m[:, :, None])[:, :, 0] + Hb[:, :3, 3]
        J6 = self.dh.J
        E = P - x
        f = w[:, None] * E
        cost = float((f * E).sum())
        wr = np.empty((P.shape[0], 6))
        wr[:, :3] = f
        px, py, pz = P[:, 0], P[:, 1], P[:, 2]
        fx, fy, fz = f[:, 0], f[:, 1], f[:, 2]
        wr[:, 3] = py * fz - pz * fy
        wr[:, 4] = pz * fx - px * fz
        wr[:, 5] = px * fy - py * fx
        g = ((self.A @ wr) @ J6 * self.Sb).sum(axis=0)
        dw = self.w - w
        if dw.any():                                                 # markers absent here
            m_ = np.flatnonzero(dw)
            p = P[m_]
            B = np.zeros((m_.size, 3, 6))
            B[:, 0, 0] = B[:, 1, 1] = B[:, 2, 2] = 1.0
            B[:, 0, 4], B[:, 0, 5] = p[:, 2], -p[:, 1]
            B[:, 1, 3], B[:, 1, 5] = -p[:, 2], p[:, 0]
            B[:, 2, 3], B[:, 2, 4] = p[:, 1], -p[:, 0]
            Jm = (B @ J6) * mk.support[m_][:, None, :]
            H -= np.einsum("m,mai,maj->ij", dw[m_], Jm, Jm)
        if self.task_idx.size:
            e = q[self.task_idx] - self.task_val
            cost += float((e * e) @ self.task_w)
            g[self.task_idx] += self.task_w * e
            H[self.task_idx, self.task_idx] += self.task_w
        return cost, g, H

    def step1(self, q, g, H, lam: float):
        """:meth:`step` of one frame."""
        frozen = None
        if self.bounded:
            frozen = ((q <= self.lo + 1e-12) & (g > 0)) | ((q >= self.hi - 1e-12) & (g < 0))
            frozen = frozen if frozen.any() else None
        dq = None if self.native is None else self.native.step1(H, g, lam, frozen)
        if dq is None:
            dq = self._dq1(g, H, lam, frozen)
        qn = q + dq if self.euclid else pin.integrate(self.model, q, dq)
        if self.bounded:
            qn = np.clip(qn, self.lo, self.hi)
        return qn

    def _dq1(self, g, H, lam, frozen):
        """The step of :meth:`step1` with LAPACK."""
        i = self.diag
        A = H.copy()
        d = A.reshape(-1)[::A.shape[0] + 1]                          # a view of the diagonal
        d += lam * (d + 1e-9)
        b = -g
        if frozen is not None:
            A[frozen, :] = 0.0
            A[:, frozen] = 0.0
            A[i, i] = np.where(frozen, 1.0, A[i, i])
            b = np.where(frozen, 0.0, b)
        lu, piv, dq, info = _gesv(A, b)          # LAPACK's LU solve, as np.linalg.solve, less overhead
        if info != 0:
            dq = np.linalg.solve(A, b)              # raises LinAlgError on a singular system
        return dq

    def _evaluator1(self, x, w):
        """q -> :meth:`evaluate1` (q, x, w), from ``native`` when it is compiled."""
        if self.native is None:
            return lambda q: self.evaluate1(q, x, w)
        fr, one, ti = self.native.frame(x, w), self.native.one, self.task_idx
        if not ti.size:
            return lambda q: one(q, fr)
        tv, tw = self.task_val, self.task_w

        def ev(q):
            cost, g, H = one(q, fr)
            e = q[ti] - tv
            g[ti] += tw * e
            H[ti, ti] += tw
            return cost + float((e * e) @ tw), g, H
        return ev

    def solve1(self, q, x, w, max_iter):
        """Levenberg-Marquardt on one frame (less bookkeeping than ``solve``).
        Returns q, cost, iterations, converged."""
        q = np.asarray(q, float)
        evaluate1 = self._evaluator1(x, w)
        cost, g, H = evaluate1(q)
        lam = 1e-6
        for it in range(1, max_iter + 1):
            qn = self.step1(q, g, H, lam)
            d = qn - q if self.euclid else pin.difference(self.model, q, qn)
            if float(np.abs(d).max()) < self.tol:
                return qn, cost, it, True
            cn, gn, Hn = evaluate1(qn)
            if cn <= cost:
                done = cost - cn <= self.ftol * max(cost, 1e-30)
                q, cost, g, H = qn, cn, gn, Hn
                lam = max(lam * 0.1, 1e-9)
                if done:
                    return q, cost, it, True
            else:
                lam = lam * 10.0
                if lam > 1e8:
                    return q, cost, it, bool(cn - cost <= 1e-12 * cost)
        return q, cost, max_iter, False

    def solve(self, Q, X, W, max_iter):
        """Levenberg-Marquardt on all frames at once (each frame its own damping and stop).
        Returns Q, cost (T,), iterations (T,), converged (T,)."""
        Q = np.array(Q, dtype=float)
        T = Q.shape[0]
        cost, g, H = self.evaluate(Q, X, W)
        lam = np.full(T, 1e-6)
        it = np.zeros(T, dtype=int)
        done = np.zeros(T, dtype=bool)
        conv = np.zeros(T, dtype=bool)
        for _ in range(max_iter):
            a = np.flatnonzero(~done)
            if a.size == 0:
                break
            full = a.size == T                                  # no copies while all are active
            Qa = Q if full else Q[a]
            Qn = self.step(Qa, g if full else g[a], H if full else H[a], lam if full else lam[a])
            it[a] += 1
            small = self._dmax(Qa, Qn) < self.tol
            s = a[small]
            Q[s], done[s], conv[s] = Qn[small], True, True      # a tiny step: take it and stop
            b, Qb = a[~small], Qn[~small]
            if b.size == 0:
                break
            cn, gn, Hn = self.evaluate(Qb, X[b], W[b])
            acc = cn <= cost[b]
            ba = b[acc]
            rel = (cost[ba] - cn[acc]) <= self.ftol * np.maximum(cost[ba], 1e-30)
            Q[ba], g[ba], H[ba], cost[ba] = Qb[acc], gn[acc], Hn[acc], cn[acc]
            lam[ba] = np.maximum(lam[ba] * 0.1, 1e-9)
            done[ba[rel]] = conv[ba[rel]] = True
            br = b[~acc]
            lam[br] *= 10.0
            stuck = br[lam[br] > 1e8]
            done[stuck] = True
            conv[stuck] = (cost[stuck] - cn[~acc][lam[br] > 1e8]) > -1e-12 * np.maximum(cost[stuck], 1e-30)
        return Q, cost, it, conv
