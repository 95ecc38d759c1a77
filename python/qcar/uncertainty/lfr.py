"""The trim-point LFRs of the rig's plant (seed paper eq. 20 and a reduced one).

    paper_lfr    every varying entry of S its own rational function of delta_TP (eq. 20)
    reduced_lfr  shared rows, one polynomial matrix fit, Ho-Kalman order reduction of the
                 delta_TP part: far fewer delta_TP repetitions at the same accuracy
    point_lfr    the exact linearisation at one mass, only the strut rates uncertain
    plant_lfr    the spec's kind (paper or reduced); uncertain_model: its UncertainSystem

All uncertain atoms are normalised real scalars in [-1, 1] (ureal with nominal 0), as
qcar.robust objects; the fit-error report says how far the LFR is from the exact linearisation.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from qcar.plant.linear import STATES
from qcar.plant.params import Params
from qcar.robust import UncertainSystem, UReal

from .friction import with_friction
from .spec import DC, DD, FR, FRD, TP, UncertaintySpec, delta_tp
from .trimfit import EntryFit, TrimData, default_masses, fit_entries, fit_report, system_matrices, trim_data

__all__ = ["PlantLFR", "paper_lfr", "reduced_lfr", "point_lfr", "plant_lfr", "uncertain_model",
           "WELL_POSED_RADIUS"]


class _Builder:
    """Accumulates a static LFR: [z; o] = [[Mzw, Mzv], [Mow, Mov]] [w; v], one scalar
    channel w_j = delta_j z_j at a time."""

    def __init__(self, no, nv):
        self.no, self.nv = no, nv
        self.Mov = np.zeros((no, nv))
        self.zw, self.zv, self.ow = [], [], []  # per channel: z row over w, z row over v, o column
        self.occ = []

    @property
    def nw(self):
        return len(self.occ)

    def add(self, atom, n, z_from_v, z_from_w, Mzz):
        """n new channels with z_new = z_from_v v + z_from_w w_old + Mzz w_new; returns their indices."""
        start = self.nw
        z_from_v, z_from_w = np.atleast_2d(z_from_v), np.atleast_2d(z_from_w)
        for j in range(n):
            self.occ.append((atom, 1, 1))
            self.zv.append(np.array(z_from_v[j], float))
            self.zw.append(np.concatenate([z_from_w[j][:start] if start else np.zeros(0), Mzz[j]]))
            self.ow.append(np.zeros(self.no))
        return list(range(start, start + n))

    def matrices(self):
        nw = self.nw
        Mzw = np.zeros((nw, nw))
        for r, row in enumerate(self.zw):
            Mzw[r, :len(row)] = row
        Mzv = np.array(self.zv).reshape(nw, self.nv)
        Mow = np.array(self.ow).T.reshape(self.no, nw)
        return Mzw, Mzv, Mow, self.Mov


def _atoms():
    return {n: UReal(n, 0.0, -1.0, 1.0) for n in (TP, DC, DD)}


def _add_function(b: _Builder, fit: EntryFit, src_v=None, src_w=None, atom=None):
    """Realise fit(delta_TP) * (input) with order-many delta_TP channels; the input is the v
    column src_v or the w channel src_w.  Returns (w indices, c, d): output = c . w[idx] + d input."""
    Af, bf, cf, df = fit.realisation()
    n = fit.order
    if n == 0:
        return [], np.zeros(0), float(df[0, 0])
    zv = np.zeros((n, b.nv))
    zw = np.zeros((n, max(b.nw, 1)))
    if src_v is not None:
        zv[:, src_v] = bf[:, 0]
    else:
        zw[:, src_w] = bf[:, 0]
    idx = b.add(atom, n, zv, zw, Af)
    return idx, cf[0], float(df[0, 0])


def _route(b: _Builder, out_row, idx, c, d, src_v=None, src_w=None):
    """o[out_row] += c . w[idx] + d * input."""
    for j, cj in zip(idx, c):
        b.ow[j][out_row] += cj
    if src_v is not None:
        b.Mov[out_row, src_v] += d
    else:
        b.ow[src_w][out_row] += d


@dataclass
class PlantLFR:
    """The uncertain plant: an UncertainSystem with inputs ``inputs``, outputs ``outputs``,
    the fits it was built from and their error report, and the Delta size per atom."""

    sys: UncertainSystem
    outputs: list
    inputs: list
    spec: UncertaintySpec
    kind: str
    sizes: dict
    report: list = field(default_factory=list)
    friction: object = None     # the friction screening's FrictionMap when its channel is in sys

    @property
    def size(self) -> int:
        return int(sum(self.sizes.values()))

    def at(self, m_C=None, delta=None, dc=0.0, dd=0.0, df=-1.0):
        """The plant (python-control StateSpace) at mass m_C [kg] (or delta_TP) and delta_c, delta_d
        (and the friction screening's delta_f: -1 is no added damping; its describing-function
        error at its nominal 0)."""
        d = float(delta_tp(self.spec, m_C)) if delta is None else float(delta)
        vals = {n: v for n, v in ((TP, d), (DC, dc), (DD, dd), (FR, df), (FRD, np.zeros((1, 1))))
                if n in self.sys.uncertainty}
        return self.sys.evaluate(vals) if vals else self.sys.nominal


def _to_system(b: _Builder, nx: int) -> UncertainSystem:
    """Close xdot = ... with integrators: static LFR of S -> dynamic UncertainSystem."""
    Mzw, Mzv, Mow, Mov = b.matrices()
    A = Mov[:nx, :nx]
    B = np.hstack([Mow[:nx], Mov[:nx, nx:]])
    C = np.vstack([Mzv[:, :nx], Mov[nx:, :nx]])
    D = np.block([[Mzw, Mzv[:, nx:]], [Mow[nx:], Mov[nx:, nx:]]])
    return UncertainSystem(A, B, C, D, b.occ)


def _sizes(occ):
    out = {}
    for a, _, _ in occ:
        out[a.name] = out.get(a.name, 0) + 1
    return out


def paper_lfr(p: Params, spec: UncertaintySpec, outputs=("z_C_dot",), inputs=("F_act",), n_points: int = 5,
              order: int = 2, check_points: int = 221, check: TrimData | None = None) -> PlantLFR:
    """Eq. (20): every varying entry of S gets its own rational function of delta_TP (order
    ``order`` repetitions) for alpha and, where delta_c/delta_d enter, one delta_c/delta_d
    channel followed by another rational function for beta.  Fitted on n_points trim points
    (the paper: five), the error reported on check_points masses (or on ``check``: trim_data of
    the same outputs and inputs, when the caller has it already)."""
    data = trim_data(p, spec, default_masses(spec, n_points), outputs, inputs)
    fits = fit_entries(data, order)
    at = _atoms()
    no, nv = data.alpha.shape[1:]
    b = _Builder(no, nv)
    kinds = ("alpha", "beta_c", "beta_d")
    for (kind, i, k), f in sorted(fits.items(), key=lambda t: (kinds.index(t[0][0]), t[0][1:])):
        if kind == "alpha":
            idx, c, d = _add_function(b, f, src_v=k, atom=at[TP])
            _route(b, i, idx, c, d, src_v=k)
        else:
            unc = at[DC] if kind == "beta_c" else at[DD]
            zv = np.zeros((1, nv))
            zv[0, k] = 1.0
            (wu,) = b.add(unc, 1, zv, np.zeros((1, b.nw)), np.zeros((1, 1)))
            idx, c, d = _add_function(b, f, src_w=wu, atom=at[TP])
            _route(b, i, idx, c, d, src_w=wu)
    sys = _to_system(b, len(STATES))
    if check is None:
        check = trim_data(p, spec, default_masses(spec, check_points), outputs, inputs)
    return PlantLFR(sys, list(outputs), list(inputs), spec, "paper", _sizes(b.occ), fit_report(fits, check))


def _varying(Y, rtol=1e-9):
    """Mask (no, nv) of entries of the stack Y (N, no, nv) that change over the range."""
    scale = np.abs(Y).max(axis=0)
    return np.ptp(Y, axis=0) > rtol * np.maximum(scale, 1e-300)


def _row_groups(F):
    """Group identical rows of the stack F (N, r, q) (e.g. the z_C_ddot output row is the
    z_C_dot-derivative row of A): one realisation serves all rows of a group."""
    groups = []
    for i in range(F.shape[1]):
        for g in groups:
            if np.allclose(F[:, i], F[:, g[0]], rtol=1e-12, atol=0):
                g.append(i)
                break
        else:
            groups.append([i])
    return groups


def _ho_kalman(P, n):
    """Order-n realisation (A, B, C) of the Markov parameters P[0..k-1] (each r x q):
    sum_i P[i] delta^(i+1) = C delta (I - delta A)^-1 B, truncated balanced in the
    Hankel singular values (exact when n is the Hankel rank)."""
    k, r, q = P.shape
    H = np.zeros(((k + 1) * r, (k + 1) * q))
    for a in range(k + 1):
        for b in range(k + 1):
            if a + b < k:
                H[a * r:(a + 1) * r, b * q:(b + 1) * q] = P[a + b]
    U, s, Vt = np.linalg.svd(H)
    sq = np.sqrt(s[:n])
    O = U[:, :n] * sq
    Ct = sq[:, None] * Vt[:n]
    C, B = O[:r], Ct[:, :q]
    A = np.linalg.lstsq(O[:-r], O[r:], rcond=None)[0]
    return A, B, C, s


def _refine_bc(A, B, C, P0, d, F, sweeps=6):
    """Truncated Ho-Kalman keeps A but its B, C, P0 are not the best for the truncated order:
    with A fixed, F(delta) = P0 + C Phi(delta) B (Phi = delta (I - delta A)^-1) is linear in
    (P0, B) for fixed C and in (P0, C) for fixed B; alternate the two least-squares problems
    on the (scaled) fit data F (N, r, q)."""
    n = A.shape[0]
    Phi = np.array([dk * np.linalg.inv(np.eye(n) - dk * A) for dk in d])  # (N, n, n)
    N, r, q = F.shape
    for _ in range(sweeps):
        G = Phi @ B                                       # (N, n, q): F - P0 = C G
        Gs = np.transpose(G, (0, 2, 1)).reshape(N * q, n)
        R = np.transpose(F - P0[None], (0, 2, 1)).reshape(N * q, r)
        C = np.linalg.lstsq(Gs, R, rcond=None)[0].T
        H = C @ Phi                                       # (N, r, n): F[:, :, j] = P0[:, j] + H B[:, j]
        Y = np.concatenate([np.eye(r)[None].repeat(N, 0), H], axis=2)   # (N, r, r + n)
        sol = np.linalg.lstsq(Y.reshape(N * r, r + n), F.reshape(N * r, q), rcond=None)[0]
        P0, B = sol[:r], sol[r:]
    return P0, B, C


def _eval_real(A, B, C, P0, d):
    """P0 + C d (I - d A)^-1 B at one delta, or at an array of them (one solve for the stack)."""
    n = A.shape[0]
    d = np.asarray(d, float)[..., None, None]
    return P0 + (C @ np.linalg.solve(np.eye(n) - d * A, d * B) if n else 0.0 * d)


WELL_POSED_RADIUS = 0.8  # LFR poles in delta_TP must lie beyond |delta| = 1.25


def _reduced_matrix_fit(dl, F, dcheck, Fcheck, target, max_degree=8):
    """Polynomial fit of the stack F(delta) (N, r, q) and the smallest Ho-Kalman order that
    keeps every entry's error (relative to the entry's largest value) <= target on the check
    grid.  Returns (P0, A, B, C, max_rel_error_per_entry)."""
    sr = np.abs(Fcheck).max(axis=(0, 2))
    sc = np.abs(Fcheck).max(axis=(0, 1))
    sr[sr == 0], sc[sc == 0] = 1.0, 1.0
    ent = np.maximum(np.abs(Fcheck).max(axis=0), 1e-300)
    Fs = F / sr[None, :, None] / sc[None, None, :]
    coefs = {}
    for deg in range(1, max_degree + 1):
        c = np.polynomial.polynomial.polyfit(dl, Fs.reshape(len(dl), -1), deg)
        coefs[deg] = c.reshape(deg + 1, *F.shape[1:])
    best = None
    # smallest LFR order first: for each order try every polynomial degree
    for n in range(1, max_degree * min(F.shape[1:]) + 1):
        for deg in range(max(1, (n + min(F.shape[1:]) - 1) // min(F.shape[1:])), max_degree + 1):
            coef = coefs[deg]
            A, Bs, Cs, _ = _ho_kalman(coef[1:], n)
            if A.size and np.max(np.abs(np.linalg.eigvals(A))) >= WELL_POSED_RADIUS:
                # det(I - delta A) = 0 at delta = 1/lambda: a pole of the LFR inside (or near) the
                # range, hidden between the grid points by a tiny residue but seen by mu
                continue
            P0s, Bs, Cs = _refine_bc(A, Bs, Cs, coef[0], dl, Fs)  # on the fit points, not the check grid
            P0 = P0s * sr[:, None] * sc[None, :]
            B, C = Bs * sc[None, :], Cs * sr[:, None]
            err = np.abs(_eval_real(A, B, C, P0, dcheck) - Fcheck).max(axis=0)
            rel = err / ent
            if best is None or rel.max() < best[4].max():
                best = (P0, A, B, C, rel)
            if rel.max() <= target:
                return P0, A, B, C, rel
    return best


def reduced_lfr(p: Params, spec: UncertaintySpec, outputs=("z_C_dot",), inputs=("F_act",), n_points: int = 17,
                target: float | None = None, check_points: int = 221, paper: PlantLFR | None = None) -> PlantLFR:
    """The uncertain plant with far fewer delta_TP repetitions.

    Only the rows of S that vary with the mass need delta_TP (xdot_2, xdot_4 and outputs
    built from them); identical rows share one realisation; the columns are the varying
    v entries plus one column per delta_c/delta_d channel, so alpha and beta share the same
    delta_TP block (a common denominator: all entries of a row use the same LFR states).
    The matrix function is fitted by one polynomial in delta_TP (degree chosen automatically)
    and realised with the smallest Ho-Kalman order whose error, relative to each entry's
    largest value on a check_points grid, stays below ``target`` (default: the largest such
    error of the paper's LFR, i.e. the same accuracy)."""
    check = trim_data(p, spec, default_masses(spec, check_points), outputs, inputs)
    if target is None:
        paper = paper or paper_lfr(p, spec, outputs, inputs, check=check)
        target = max(r["max_rel"] for r in paper.report)
    data = trim_data(p, spec, default_masses(spec, n_points), outputs, inputs)
    no, nv = data.alpha.shape[1:]
    at = _atoms()
    # delta_c / delta_d channels: one per nonzero column of beta
    unc_cols = [(at[DC], k, data.beta_c) for k in range(nv) if np.abs(data.beta_c[:, :, k]).max() > 0]
    unc_cols += [(at[DD], k, data.beta_d) for k in range(nv) if np.abs(data.beta_d[:, :, k]).max() > 0]

    def stack(dat, betas):
        return np.concatenate([dat.alpha] + [bb[:, :, [k]] for _, k, bb in betas], axis=2)

    F, Fc = stack(data, unc_cols), stack(check, [(a, k, getattr(check, "beta_c" if a.name == DC else "beta_d"))
                                                 for a, k, _ in unc_cols])
    var = _varying(Fc)
    b = _Builder(no, nv)
    wu = []
    for a, k, _ in unc_cols:
        zv = np.zeros((1, nv))
        zv[0, k] = 1.0
        wu += b.add(a, 1, zv, np.zeros((1, max(b.nw, 1))), np.zeros((1, 1)))
    blocks = _fit_blocks(var, np.abs(Fc).max(axis=0))
    fitted = np.zeros(var.shape, bool)
    for rows, cols in blocks:
        fitted[np.ix_(rows, cols)] = True
    const = Fc.mean(axis=0)
    row_max = np.abs(Fc).max(axis=(0, 2))[:, None]
    const[np.abs(Fc).max(axis=0) <= 1e-12 * row_max] = 0.0   # round-off of a structural zero
    for i in range(no):          # entries outside every block do not vary: constant feedthrough
        for j in range(F.shape[2]):
            if not fitted[i, j]:
                _add_const(b, i, j, const[i, j], nv, wu)
    rel_all = np.zeros((no, F.shape[2]))
    for rows, cols in blocks:
        groups = _row_groups(Fc[:, rows][:, :, cols])
        reps = [rows[g[0]] for g in groups]
        sub = np.ix_(range(len(data.delta)), reps, cols)
        subc = np.ix_(range(len(check.delta)), reps, cols)
        P0, A, B, C, rel = _reduced_matrix_fit(data.delta, F[sub], check.delta, Fc[subc], target)
        n = A.shape[0]
        zv = np.zeros((n, nv))
        zw = np.zeros((n, max(b.nw, 1)))
        for jj, j in enumerate(cols):
            if j < nv:
                zv[:, j] = B[:, jj]
            else:
                zw[:, wu[j - nv]] = B[:, jj]
        idx = b.add(at[TP], n, zv, zw, A)
        for gi, g in enumerate(groups):
            for r in g:
                i = rows[r]
                for jj, j in enumerate(cols):
                    _add_const(b, i, j, P0[gi, jj], nv, wu)
                    rel_all[i, j] = rel[gi, jj]
                for t, wi in enumerate(idx):
                    b.ow[wi][i] += C[gi, t]
    rows = sorted({i for r, _ in blocks for i in r})
    cols = sorted({j for _, c in blocks for j in c})
    sys = _to_system(b, len(STATES))
    report = [dict(kind="reduced", row=i, col=j, order=None, max_abs=float(rel_all[i, j] * np.abs(Fc[:, i, j]).max()),
                   max_rel=float(rel_all[i, j])) for i in rows for j in cols if fitted[i, j]]
    return PlantLFR(sys, list(outputs), list(inputs), spec, "reduced", _sizes(b.occ), report)


def _fit_blocks(var, ent):
    """The (rows, cols) blocks that get one delta_TP realisation each.  The rows that vary,
    over the union of the varying columns, share one block -- except rows with an entry that
    is identically zero there (e.g. the deflection row depends on phi alone): a shared
    realisation would put a fit error into an exact zero, and no relative error can be
    measured on it.  Those rows are grouped by the columns in which they vary, one block per
    pattern, so every fitted entry is nonzero somewhere in the range and the others stay exact.
    An entry below 1e-12 of its row's largest is round-off of a structural zero (the tyre
    load's F_act column is 1e-17 at some masses)."""
    ent = np.where(ent > 1e-12 * ent.max(axis=1, keepdims=True), ent, 0.0)
    var = var & (ent > 0)
    rows = [i for i in range(var.shape[0]) if var[i].any()]
    cols = [j for j in range(var.shape[1]) if var[:, j].any()]
    main = [i for i in rows if (ent[i, cols] > 0).all()]
    blocks = [(main, cols)] if main else []
    patterns = {}
    for i in rows:
        if i not in main:
            patterns.setdefault(tuple(np.flatnonzero(var[i])), []).append(i)
    return blocks + [(r, list(c)) for c, r in patterns.items()]


def _add_const(b: _Builder, i, j, value, nv, wu):
    if value == 0:
        return
    if j < nv:
        b.Mov[i, j] += value
    else:
        b.ow[wu[j - nv]][i] += value


def plant_lfr(p: Params, spec: UncertaintySpec, kind: str | None = None, order: int | None = None,
              Ts: float | None = None, **kw) -> PlantLFR:
    """The plant LFR of the spec's kind: the paper's (rational fits of the spec's order) or the
    reduced one; ``kind``/``order`` replace the spec's. With spec.friction the friction screening's
    added strut damping (qcar.uncertainty.friction) is closed around it (``Ts``: with the range of
    the sampled-data loop at that sample time)."""
    spec = spec.with_lfr(kind, order)
    spec.validate()
    plant = paper_lfr(p, spec, order=spec.order, **kw) if spec.lfr == "paper" else reduced_lfr(p, spec, **kw)
    return _screened(p, spec, plant, Ts)


def _screened(p: Params, spec: UncertaintySpec, plant: PlantLFR, Ts: float | None = None) -> PlantLFR:
    """The plant with the friction screening's channel when the spec asks for it."""
    if not spec.friction:
        return plant
    sys, fm = with_friction(p, spec, plant.sys, plant.inputs, Ts)
    return PlantLFR(sys, plant.outputs, plant.inputs, spec, plant.kind, _sizes(sys.occ), plant.report, fm)


def uncertain_model(p: Params, spec: UncertaintySpec | None = None, outputs=("z_C_dot",),
                    inputs=("F_act",)) -> UncertainSystem:
    """The rig's uncertain plant over the spec's payload range (default: UncertaintySpec()) as a
    qcar.robust UncertainSystem from ``inputs`` to ``outputs`` (names of qcar.plant.linear's
    INPUTS and OUTPUTS; states and signals are deviations from the trim), with the uncertain
    atoms delta_TP (the payload, eq. 18), delta_c and delta_d (the strut rates, eq. 15)."""
    spec = UncertaintySpec() if spec is None else spec
    return plant_lfr(p, spec.check(p), outputs=tuple(outputs), inputs=tuple(inputs)).sys


def point_lfr(p: Params, spec: UncertaintySpec, m_C: float, outputs=("z_C_dot",), inputs=("F_act",)) -> PlantLFR:
    """The exact linearisation at one mass m_C [kg] with only delta_c, delta_d uncertain
    (no fit): the plant of the gridded analysis."""
    alpha, bc, bd = system_matrices(p, m_C, spec, outputs, inputs)
    no, nv = alpha.shape
    at = _atoms()
    b = _Builder(no, nv)
    b.Mov[:] = alpha
    for atom, beta in ((at[DC], bc), (at[DD], bd)):
        for k in range(nv):
            if np.abs(beta[:, k]).max() > 0:
                zv = np.zeros((1, nv))
                zv[0, k] = 1.0
                (w,) = b.add(atom, 1, zv, np.zeros((1, max(b.nw, 1))), np.zeros((1, 1)))
                b.ow[w][:] = beta[:, k]
    plant = PlantLFR(_to_system(b, len(STATES)), list(outputs), list(inputs), spec, f"point {m_C:g} kg", _sizes(b.occ))
    return _screened(p, spec, plant)
