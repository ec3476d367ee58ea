#!/usr/bin/env python3
"""Study of a fully linearly implicit step for shearjam (docs/studies/implicit_step.md).

Harmonic bidisperse disks under Lees-Edwards, stress ensemble, exactly as the
program (docs/model.md): reduced coordinates (x_i, y_i) and the strain gamma,
lab separation r_ij = ([x_i - x_j]_Lx + gamma [y_i - y_j]_Ly, [y_i - y_j]_Ly),
V = (1/2)(1 - r/d)^2, dx/dt = D (F_x - gamma F_y), dy/dt = D F_y,
dgamma/dt = D_gamma (A sigma - dU/dgamma).

In reduced coordinates q = (x_1, y_1, ..., x_N, y_N, gamma) the dynamics is a
gradient flow f(q) = -Mob(gamma) grad (U - A sigma gamma) with
Mob = diag(D M_i, D_gamma), M_i = [[1 + gamma^2, -gamma], [-gamma, 1]], the
inverse of T^T T, T = [[1, gamma], [0, 1]] the map to the lab frame. The
Jacobian is J = -Mob H + (dMob/dgamma grad U) e_gamma^T; the step uses
J = -Mob H (H the exact Hessian of U in q, the strain row and column
included), which a W-method may (ROS2 is second order for any W). Then
W = I - g dt J = Mob (Mob^-1 + g dt H): each stage is the symmetric system
(Mob^-1 + g dt H) k = Mob^-1 rhs, solved by preconditioned CG.

Subcommands (each prints JSON; `tables` prints the study's markdown tables):
  check FILE SIGMA              measurements of a state; Hessian against finite differences
  spectrum FILE SIGMA [--dt]    eigenvalues of Mob H: lambda_max, counts above 1/dt, cond(W)
  implicit FILE SIGMA --time T --tol TOL [--cg-frac F --warm --anticipate A --out CSV --save XYZ]
                                the fully implicit ROS2 with embedded error control over a stretch
  localerr FILE SIGMA [--dt]    one step's error against a converged reference, and its estimate
  worst FILE SIGMA [--dt]       the particle that carries one step's largest error, and its contacts
  reference RUNDIR --time T     the program's run over [0, T]: inv_eta, averages, ROS2 cost
  series RUNDIR                 the program's stability dt, accuracy-rule dt and step error
  events CSV                    the largest energy drops of an implicit run and its steps through them
  export FILE SIGMA OUT         the contact network for host/examples/cg_cost.rs
  tables [--dir DIR]            the tables of docs/studies/implicit_step.md
FILE: the program's extended XYZ (final.xyz), read with its reduced coordinates.
"""
import argparse
import json
import math
import os
import time as wall

import numpy as np
import scipy.sparse as sp
import scipy.linalg as sla

G = 1.0 + 1.0 / math.sqrt(2.0)  # ROS2's gamma, as the program (L-stable)
SMALL = 0.5 * 0.05  # the program's accuracy rule: 0.025 per step (timestep.rs)


# ---------------------------------------------------------------- reading
def read_xyz(path):
    """The program's extended XYZ (final.xyz, frames): reduced coordinates,
    radii, box and strain."""
    with open(path) as fh:
        n = int(fh.readline())
        head = fh.readline()
        rows = [fh.readline().split() for _ in range(n)]
    kv = {}
    import shlex

    for tok in shlex.split(head):
        if "=" in tok:
            k, v = tok.split("=", 1)
            kv[k] = v
    props = kv["Properties"].split(":")
    # column offsets
    cols, c = {}, 0
    for k in range(0, len(props), 3):
        name, _, cnt = props[k], props[k + 1], int(props[k + 2])
        cols[name] = (c, cnt)
        c += cnt
    a = np.array([[float(v) for v in r[1:]] for r in rows])  # species is col 0 (string)
    def col(name):
        c0, cnt = cols[name]
        return a[:, c0 - 1 : c0 - 1 + cnt]
    red = col("reduced")
    rad = col("radius")[:, 0]
    return dict(
        x=red[:, 0].copy(), y=red[:, 1].copy(), rad=rad, lx=float(kv["Lx"]), ly=float(kv["Ly"]),
        gamma=float(kv["gamma"]), strain=float(kv.get("strain", 0.0)), time=float(kv.get("Time", 0.0)),
    )


def write_xyz(path, s, q, time=0.0, strain=0.0):
    """The state in the program's extended XYZ layout (what read_xyz and the
    program's init read: reduced coordinates, radii, box, strain)."""
    n = s.n
    x, y, gam = q[0 : 2 * n : 2] % s.lx, q[1 : 2 * n : 2] % s.ly, q[2 * n]
    with open(path, "w") as fh:
        fh.write("%d\n" % n)
        fh.write('Lattice="%.17g 0 0 %.17g %.17g 0 0 0 1" Properties=species:S:1:pos:R:3:radius:R:1:type_id:I:1:reduced:R:2 '
                 'pbc="T T F" Time=%.17g strain=%.17g gamma=%.17g Lx=%.17g Ly=%.17g type_names="A B"\n'
                 % (s.lx, gam * s.ly, s.ly, time, strain, gam, s.lx, s.ly))
        for k in range(n):
            big = s.rad[k] > 0.6
            fh.write("%s %.17g %.17g 0 %.17g %d %.17g %.17g\n" % (
                "He" if big else "H", (x[k] + gam * y[k]) % s.lx, y[k], s.rad[k], 1 if big else 0, x[k], y[k]))


# ---------------------------------------------------------------- model
class Disks:
    """State and exact derivatives of harmonic disks under Lees-Edwards."""

    def __init__(self, cfg, sigma, d=1.0, dg=1.0, skin=0.4):
        self.rad = cfg["rad"]
        self.n = len(self.rad)
        self.lx, self.ly = cfg["lx"], cfg["ly"]
        self.area = self.lx * self.ly
        self.sigma, self.d, self.dg = sigma, d, dg
        self.skin = skin
        self.cand = None  # candidate pairs (i, j) and the state they were built at
        self.n_builds = 0

    # -- pairs
    def _sep(self, q, i, j):
        n = self.n
        x, y, gam = q[0 : 2 * n : 2], q[1 : 2 * n : 2], q[2 * n]
        dx = x[i] - x[j]
        dx -= self.lx * np.round(dx / self.lx)
        dy = y[i] - y[j]
        dy -= self.ly * np.round(dy / self.ly)
        rx = dx + gam * dy
        rx -= self.lx * np.round(rx / self.lx)
        return rx, dy

    def _build(self, q):
        n = self.n
        i, j = np.triu_indices(n, 1)
        rx, ry = self._sep(q, i, j)
        dij = self.rad[i] + self.rad[j]
        keep = rx * rx + ry * ry < (dij + self.skin) ** 2
        self.cand = (i[keep], j[keep], q.copy())
        self.n_builds += 1

    def contacts(self, q):
        """Overlapping pairs: i, j, rx, ry, r, d (candidates rebuilt when the
        motion since the last build could have brought a new pair into range)."""
        n = self.n
        if self.cand is None:
            self._build(q)
        else:
            q0 = self.cand[2]
            dq = q - q0
            gam = max(abs(q[2 * n]), abs(q0[2 * n]))
            move = np.abs(dq[0 : 2 * n : 2]) + (1 + gam) * np.abs(dq[1 : 2 * n : 2])
            if 2 * move.max() + 2.0 * abs(dq[2 * n]) > 0.9 * self.skin:
                self._build(q)
        i, j, _ = self.cand
        rx, ry = self._sep(q, i, j)
        r = np.sqrt(rx * rx + ry * ry)
        dij = self.rad[i] + self.rad[j]
        c = r < dij
        return i[c], j[c], rx[c], ry[c], r[c], dij[c]

    # -- forces and the right-hand side
    def eval(self, q):
        """f(q), -grad(U - A sigma gamma) (= Mob^-1 f), and the measurements."""
        n = self.n
        i, j, rx, ry, r, dij = self.contacts(q)
        gam = q[2 * n]
        ov = 1.0 - r / dij
        vp = -ov / dij  # V'(r)
        ux, uy = rx / r, ry / r
        fx = np.zeros(n)
        fy = np.zeros(n)
        np.add.at(fx, i, -vp * ux)
        np.add.at(fy, i, -vp * uy)
        np.add.at(fx, j, vp * ux)
        np.add.at(fy, j, vp * uy)
        du = np.sum(vp * ux * ry)
        f = np.empty(2 * n + 1)
        f[0 : 2 * n : 2] = self.d * (fx - gam * fy)
        f[1 : 2 * n : 2] = self.d * fy
        gdot = self.dg * (self.area * self.sigma - du)
        f[2 * n] = gdot
        b = np.empty(2 * n + 1)  # -grad (U - A sigma gamma) = Mob^-1 f
        b[0 : 2 * n : 2] = fx
        b[1 : 2 * n : 2] = gam * fx + fy
        b[2 * n] = self.area * self.sigma - du
        speed = self.d * np.sqrt(fx * fx + fy * fy)
        meas = dict(
            energy=0.5 * np.sum(ov * ov) / n,
            pressure=np.sum(-vp * r) / (2 * self.area),
            p_xy=du / self.area,
            gamma_dot=gdot,
            max_speed=speed.max(),
            contact_number=2.0 * len(i) / n,
            sum_f2=np.sum(fx * fx + fy * fy),
            du_dgamma=du,
        )
        return f, b, meas

    # -- Hessian
    def hessian(self, q, strain=True, anticipate=0.0):
        """Exact Hessian of U in q (sparse, (2N+1)^2; without the strain row
        and column when strain=False). With anticipate > 0 the pairs not in
        contact but closer than that gap enter too, with the normal stiffness
        a contact would have (V'' = 1/d^2, no tension term): a W that already
        treats as stiff the contacts a step may make (a W-method stays second
        order for any W)."""
        n = self.n
        i, j, rx, ry, r, dij = self.contacts(q)
        if anticipate > 0:
            ci, cj, _ = self.cand
            crx, cry = self._sep(q, ci, cj)
            cr = np.sqrt(crx * crx + cry * cry)
            cd = self.rad[ci] + self.rad[cj]
            near = (cr >= cd) & (cr < cd + anticipate)
            i, j = np.concatenate([i, ci[near]]), np.concatenate([j, cj[near]])
            rx, ry = np.concatenate([rx, crx[near]]), np.concatenate([ry, cry[near]])
            r, dij = np.concatenate([r, cr[near]]), np.concatenate([dij, cd[near]])
        gam = q[2 * n]
        ov = np.maximum(1.0 - r / dij, 0.0)
        vp = -ov / dij
        vpp = 1.0 / (dij * dij)
        ux, uy = rx / r, ry / r
        t = vp / r
        kxx = vpp * ux * ux + t * (1 - ux * ux)
        kxy = (vpp - t) * ux * uy
        kyy = vpp * uy * uy + t * (1 - uy * uy)
        # T^T K T, T = [[1, gam], [0, 1]]
        axx = kxx
        axy = kxx * gam + kxy
        ayy = gam * gam * kxx + 2 * gam * kxy + kyy
        m = 2 * n + (1 if strain else 0)
        rows, cols, vals = [], [], []
        for (a, b, s) in ((i, i, 1.0), (j, j, 1.0), (i, j, -1.0), (j, i, -1.0)):
            for (da, db, v) in ((0, 0, axx), (0, 1, axy), (1, 0, axy), (1, 1, ayy)):
                rows.append(2 * a + da)
                cols.append(2 * b + db)
                vals.append(s * v)
        if strain:
            # d r / d gamma = (dy, 0): H[q_i, gamma] = T^T K (dy, 0) + V' ux e_y
            gx = kxx * ry
            gy = (gam * kxx + kxy) * ry + vp * ux
            for (a, s) in ((i, 1.0), (j, -1.0)):
                for (da, v) in ((0, gx), (1, gy)):
                    rows += [2 * a + da, np.full_like(a, 2 * n)]
                    cols += [np.full_like(a, 2 * n), 2 * a + da]
                    vals += [s * v, s * v]
            rows.append(np.array([2 * n]))
            cols.append(np.array([2 * n]))
            vals.append(np.array([np.sum(kxx * ry * ry)]))
        h = sp.coo_matrix(
            (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(m, m)
        ).tocsr()
        return h

    def mob_blocks(self, q, strain=True):
        """Mob^-1 (sparse) and the 2x2 blocks of Mob (for preconditioning)."""
        n = self.n
        gam = q[2 * n]
        d = self.d
        blk_inv = np.array([[1.0, gam], [gam, 1.0 + gam * gam]]) / d
        mats = [blk_inv] * n
        minv = sp.block_diag(mats, format="csr")
        if strain:
            minv = sp.block_diag([minv, sp.csr_matrix([[1.0 / self.dg]])], format="csr")
        return minv

    def sym_mob_sqrt(self, q, strain=True):
        """Mob^(1/2) (dense blocks), to symmetrise Mob H."""
        n = self.n
        gam = q[2 * n]
        m = np.array([[1 + gam * gam, -gam], [-gam, 1.0]]) * self.d
        w, v = np.linalg.eigh(m)
        s = v @ np.diag(np.sqrt(w)) @ v.T
        out = sp.block_diag([s] * n, format="csr")
        if strain:
            out = sp.block_diag([out, sp.csr_matrix([[math.sqrt(self.dg)]])], format="csr")
        return out


def state_vector(cfg):
    n = len(cfg["rad"])
    q = np.empty(2 * n + 1)
    q[0 : 2 * n : 2] = cfg["x"]
    q[1 : 2 * n : 2] = cfg["y"]
    q[2 * n] = cfg["gamma"]
    return q


# ---------------------------------------------------------------- linear algebra
def pcg(a, b, pinv, x0=None, rtol=1e-4, maxiter=5000, atol=0.0):
    """Preconditioned CG on the symmetric a (matvecs counted). Stops when the
    residual's preconditioned norm falls below rtol times the right-hand
    side's. Returns x, iterations, and whether the matrix showed a
    non-positive curvature (an indefinite W: not CG's problem any more)."""
    x = np.zeros_like(b) if x0 is None else x0.copy()
    r = b - a @ x if x0 is not None else b.copy()
    z = pinv(r)
    bn = math.sqrt(max(b @ pinv(b), 1e-300))
    rz = r @ z
    p = z.copy()
    it = 0
    indefinite = False
    def done(r, rz):
        if atol > 0:  # absolute: the 2-norm of the residual bounds the stage's error (W >= ~1)
            return math.sqrt(r @ r) <= atol
        return math.sqrt(abs(rz)) <= rtol * bn

    if done(r, rz):
        return x, 0, indefinite
    while it < maxiter:
        ap = a @ p
        it += 1
        pap = p @ ap
        if pap <= 0:
            indefinite = True
            break
        al = rz / pap
        x += al * p
        r -= al * ap
        z = pinv(r)
        rz2 = r @ z
        if done(r, rz2):
            break
        p = z + (rz2 / rz) * p
        rz = rz2
    return x, it, indefinite


def block_jacobi(a, n, strain=True):
    """Inverse of the 2x2 diagonal blocks of a (and its strain entry)."""
    a = a.tocsr()
    dg = a.diagonal()
    coo = a.tocoo()
    m = (coo.row // 2 == coo.col // 2) & (coo.row % 2 == 0) & (coo.col % 2 == 1) & (coo.row < 2 * n)
    off = np.zeros(n)
    np.add.at(off, coo.row[m] // 2, coo.data[m])
    axx, ayy = dg[0 : 2 * n : 2], dg[1 : 2 * n : 2]
    det = axx * ayy - off * off
    ixx, iyy, ixy = ayy / det, axx / det, -off / det
    last = 1.0 / dg[2 * n] if strain else None

    def apply(v):
        out = np.empty_like(v)
        vx, vy = v[0 : 2 * n : 2], v[1 : 2 * n : 2]
        out[0 : 2 * n : 2] = ixx * vx + ixy * vy
        out[1 : 2 * n : 2] = ixy * vx + iyy * vy
        if strain:
            out[2 * n] = last * v[2 * n]
        return out

    return apply


# ---------------------------------------------------------------- commands
def cmd_check(args):
    cfg = read_xyz(args.file)
    s = Disks(cfg, args.sigma)
    q = state_vector(cfg)
    f, b, m = s.eval(q)
    print("measurement at the file's state:", json.dumps({k: float(v) for k, v in m.items()}))
    n = s.n
    h = s.hessian(q)
    rng = np.random.default_rng(1)
    v = rng.standard_normal(2 * n + 1)
    v[2 * n] *= 0.01
    eps = 1e-6
    _, bp, _ = s.eval(q + eps * v)
    _, bm, _ = s.eval(q - eps * v)
    fd = -(bp - bm) / (2 * eps)  # grad(U) difference = H v
    hv = h @ v
    print("Hessian-vector against finite differences: rel. error %.2e" % (np.linalg.norm(fd - hv) / np.linalg.norm(hv)))
    print("symmetry |H - H^T| = %.1e, strain mode D_gamma d2U/dgamma2 = %.4g" % (abs(h - h.T).max(), h[2 * n, 2 * n] * s.dg))


def spectrum(s, q, dts, strain_too=True):
    """Eigenvalues of Mob H (particles at fixed strain, and the full matrix with
    the strain row and column), counts above 1/dt, and cond(I + g dt Mob H)."""
    out = {}
    for label, strain in (("particles", False), ("full", True)):
        if label == "full" and not strain_too:
            continue
        h = s.hessian(q, strain=strain)
        r = s.sym_mob_sqrt(q, strain=strain)
        a = (r @ h @ r).toarray()
        a = 0.5 * (a + a.T)
        w = sla.eigh(a, eigvals_only=True)
        row = dict(lmax=float(w[-1]), lmin=float(w[0]), n_neg=int(np.sum(w < -1e-10)),
                   n_zero=int(np.sum(np.abs(w) <= 1e-10)), dim=len(w))
        for dt in dts:
            mu = 1.0 + G * dt * w
            row["above_%g" % dt] = int(np.sum(w > 1.0 / dt))
            row["cond_%g" % dt] = float(np.abs(mu).max() / np.abs(mu).min())
            row["indef_%g" % dt] = bool(mu.min() <= 0)
        # the strain mode's isolated eigenvalue aside: the second largest
        row["l2nd"] = float(w[-2])
        out[label] = row
    return out


def cmd_spectrum(args):
    cfg = read_xyz(args.file)
    s = Disks(cfg, args.sigma)
    q = state_vector(cfg)
    f, b, m = s.eval(q)
    sp_ = spectrum(s, q, args.dt)
    res = dict(file=args.file, n=s.n, sigma=args.sigma, gamma_dot=m["gamma_dot"], max_speed=m["max_speed"],
               accuracy_dt=accuracy_dt(m["max_speed"], m["gamma_dot"], 2 * s.rad.max()), **sp_)
    print(json.dumps(res))


def accuracy_dt(max_speed, gdot, cutoff):
    a = SMALL / max_speed if max_speed > 0 else math.inf
    b = SMALL / (abs(gdot) * cutoff) if gdot != 0 else math.inf
    return min(a, b)


def contact_changes(s, qa, qb):
    """Pairs in contact at one of two states and not at the other."""
    ia, ja = s.contacts(qa)[:2]
    ib, jb = s.contacts(qb)[:2]
    return int(len(np.setxor1d(ia * s.n + ja, ib * s.n + jb)))


def ros2_step(s, q, dt, f0, b0, h, minv, rtol, guess, precond, atol=0.0):
    """One fully linearly implicit ROS2 step: (Mob^-1 + g dt H) k = Mob^-1 rhs.
    Returns the new state, the embedded error estimate (largest change of a
    coordinate between the second- and first-order solutions, as the
    program's step_error), the stage vectors and the CG iterations."""
    n = s.n
    a = (minv + (G * dt) * h).tocsr()
    if precond == "block":
        pinv = block_jacobi(a, n)
    else:  # Mob: CG in the natural metric
        mob = sp.linalg.inv(minv.tocsc()).tocsr()
        pinv = lambda v: mob @ v
    k1, it1, ind1 = pcg(a, b0, pinv, x0=None if guess is None else guess[0], rtol=rtol, atol=atol)
    q1 = q + dt * k1
    f1, b1, m1 = s.eval(q1)
    rhs2 = minv @ (f1 - 2.0 * k1)
    k2, it2, ind2 = pcg(a, rhs2, pinv, x0=None if guess is None else guess[1], rtol=rtol, atol=atol)
    qn = q + dt * (1.5 * k1 + 0.5 * k2)
    s.last_changes = contact_changes(s, q, qn)
    err_vec = 0.5 * dt * (k1 + k2)
    err = float(np.abs(err_vec).max())
    return qn, err, (k1, k2), it1 + it2, (ind1 or ind2)


def cmd_implicit(args):
    """Fully implicit ROS2 with embedded-error control over a stretch of time."""
    cfg = read_xyz(args.file)
    s = Disks(cfg, args.sigma)
    q = state_vector(cfg)
    n = s.n
    t, dt = 0.0, args.dt0
    strain = 0.0
    f0, b0, m0 = s.eval(q)
    evals = 1
    n_acc = n_rej = it_tot = 0
    guess = None
    w0 = wall.time()
    out = open(args.out, "w") if args.out else None
    if out:
        out.write("time,strain,dt,err,cg_iters,accepted,energy_per_particle,pressure,p_xy,gamma_dot,max_speed,contact_number,indefinite,contact_changes\n")
    # time integrals over the stretch
    ints = dict(energy=0.0, pressure=0.0, p_xy=0.0, contact_number=0.0)
    while t < args.time:
        dt = min(dt, args.time - t, args.dt_max)
        gap = args.anticipate * 2.0 * m0["max_speed"] * dt if args.anticipate > 0 else 0.0
        h = s.hessian(q, anticipate=gap)
        minv = s.mob_blocks(q)
        atol = args.cg_frac * args.tol / dt if args.cg_frac > 0 else 0.0
        qn, err, ks, its, indef = ros2_step(s, q, dt, f0, b0, h, minv, args.rtol, guess if args.warm else None, args.precond, atol)
        evals += 1
        it_tot += its
        ok = (err <= args.tol) and not indef
        fac = 0.9 * math.sqrt(args.tol / max(err, 1e-300))
        if ok:
            fn, bn, mn = s.eval(qn)
            evals += 1
            # trapezoid on the statistics over the accepted step
            for k in ints:
                ints[k] += 0.5 * dt * (m0[k] + mn[k])
            strain += qn[2 * n] - q[2 * n]
            t += dt
            q, f0, b0, m0 = qn, fn, bn, mn
            guess = ks
            n_acc += 1
            if out:
                out.write("%.10g,%.10g,%.6g,%.4g,%d,1,%.10g,%.10g,%.10g,%.6g,%.6g,%.6g,0,%d\n" % (
                    t, strain, dt, err, its, mn["energy"], mn["pressure"], mn["p_xy"], mn["gamma_dot"], mn["max_speed"], mn["contact_number"], s.last_changes))
            dt *= min(args.grow, max(0.2, fac))
        else:
            n_rej += 1
            if out:
                out.write("%.10g,%.10g,%.6g,%.4g,%d,0,,,,,,,%d,%d\n" % (t, strain, dt, err, its, 1 if indef else 0, s.last_changes))
            dt *= min(0.9, max(0.1, fac)) if not indef else 0.3
        if wall.time() - w0 > args.wall:
            break
    steps = n_acc + n_rej
    res = dict(
        file=args.file, n=n, sigma=args.sigma, tol=args.tol, rtol=args.rtol, cg_frac=args.cg_frac, anticipate=args.anticipate, precond=args.precond, warm=args.warm,
        time=t, strain=strain, inv_eta=strain / t / args.sigma if t > 0 else None,
        accepted=n_acc, rejected=n_rej, dt_mean=t / max(n_acc, 1), cg_iters=it_tot,
        cg_per_step=it_tot / max(steps, 1), evals=evals,
        cost_units=evals + it_tot,  # force evaluations + Hessian-vector products
        cost_per_time=(evals + it_tot) / max(t, 1e-300),
        energy=ints["energy"] / t if t > 0 else None, pressure=ints["pressure"] / t if t > 0 else None,
        p_xy=ints["p_xy"] / t if t > 0 else None, contact_number=ints["contact_number"] / t if t > 0 else None,
        energy_end=m0["energy"], wall_s=wall.time() - w0, builds=s.n_builds,
    )
    if out:
        out.close()
    if args.save:
        write_xyz(args.save, s, q, t, strain)
    print(json.dumps(res))


def cmd_series(args):
    """The program's run: its dt (stability-bound), the accuracy rule's dt from
    the recorded speeds, and the step error, over the rows from --from on."""
    import csv

    summ = json.load(open(os.path.join(args.run, "summary.json")))
    rows = list(csv.DictReader(open(os.path.join(args.run, "timeseries.csv"))))
    t0 = args.t0
    if t0 < 0:  # the run's own averaging window: from its transient strain on
        t0 = next(float(r["time"]) for r in rows if float(r["strain"]) >= summ["transient"])
    rows = [r for r in rows if float(r["time"]) >= t0]
    cutoff = 1.4
    acc = np.array([accuracy_dt(float(r["max_speed"]), float(r["gamma_dot"]), cutoff) for r in rows])
    dt = np.array([float(r["dt"]) for r in rows])
    err = np.array([float(r["step_error"]) for r in rows])
    ms = np.array([float(r["max_speed"]) for r in rows])
    t = np.array([float(r["time"]) for r in rows])
    st = np.array([float(r["strain"]) for r in rows])
    half = len(rows) // 2
    res = dict(run=args.run, n=summ["n"], rho=summ["rho"], sigma=summ["sigma"], lambda_max=summ["lambda_max"],
               stable_dt=2.0 / summ["lambda_max"], dt_mean=float(dt.mean()), dt_min=float(dt.min()),
               acc_dt_median=float(np.median(acc)), acc_dt_p05=float(np.percentile(acc, 5)), acc_dt_min=float(acc.min()),
               max_speed_median=float(np.median(ms)), step_error_median=float(np.median(err)),
               step_error_p95=float(np.percentile(err, 95)), rows=len(rows),
               inv_eta_halves=[float((st[half] - st[0]) / (t[half] - t[0]) / summ["sigma"]),
                               float((st[-1] - st[half]) / (t[-1] - t[half]) / summ["sigma"])],
               inv_eta=summ.get("inv_eta"), inv_eta_err=summ.get("inv_eta_err"), jammed=summ.get("jammed"))
    print(json.dumps(res))


def exact_step(s, q, dt, h=None, filtered=False):
    """One fully implicit ROS2 step with direct sparse solves (no CG error):
    new state and the embedded error vector."""
    import scipy.sparse.linalg as sla2
    f0, b0, _ = s.eval(q)
    if h is None:
        h = s.hessian(q)
    minv = s.mob_blocks(q)
    lu = sla2.splu((minv + (G * dt) * h).tocsc())
    k1 = lu.solve(b0)
    f1, _, _ = s.eval(q + dt * k1)
    k2 = lu.solve(minv @ (f1 - 2.0 * k1))
    e = 0.5 * dt * (k1 + k2)
    if filtered:
        return q + dt * (1.5 * k1 + 0.5 * k2), e, lu.solve(minv @ e)
    return q + dt * (1.5 * k1 + 0.5 * k2), e


def cmd_localerr(args):
    """The local error of one step against a reference (the same method at
    dt/2^m, Richardson-extrapolated), and the embedded estimate, over dt."""
    cfg = read_xyz(args.file)
    s = Disks(cfg, args.sigma)
    q = state_vector(cfg)
    n = s.n
    _, _, m = s.eval(q)
    for dt in args.dt:
        q1, e, ef = exact_step(s, q, dt, filtered=True)
        # reference: 2^m substeps, and 2^(m+1), extrapolated (second order)
        def fine(k):
            qq = q.copy()
            for _ in range(2 ** k):
                qq, _ = exact_step(s, qq, dt / 2 ** k)
            return qq
        a, b = fine(args.m), fine(args.m + 1)
        ref = b + (b - a) / 3.0
        err_true = np.abs(q1 - ref)
        disp = np.abs(ref - q)
        print(json.dumps(dict(dt=dt, est_max=float(np.abs(e[:2*n]).max()), true_max=float(err_true[:2*n].max()),
                              est_filtered_max=float(np.abs(ef[:2*n]).max()),
                              ref_unc=float(np.abs(b - a)[:2*n].max() / 3.0),
                              disp_max=float(disp[:2*n].max()), strain_err_rel=float(err_true[2*n] / max(disp[2*n], 1e-300)),
                              strain_est_rel=float(abs(e[2*n]) / max(disp[2*n], 1e-300)), max_speed=m["max_speed"])))


def cmd_reference(args):
    """The program's run over [0, T] (its time series, rows on a fixed time
    grid): strain at T, inv_eta = strain / T / sigma, and the time averages of
    energy, pressure and contact number; with steps and the cost of its ROS2
    in force-evaluation units (3 per step: two evaluations and the coupling
    pass, which the callgrind count puts at 1.36 Heun steps = 2.7 units)."""
    import csv

    summ = json.load(open(os.path.join(args.run, "summary.json")))
    rows = list(csv.DictReader(open(os.path.join(args.run, "timeseries.csv"))))
    t = np.array([float(r["time"]) for r in rows])
    st = np.array([float(r["strain"]) for r in rows])
    if summ["time"] > t[-1]:  # the run's end, after the last row
        t, st = np.append(t, summ["time"]), np.append(st, summ["strain"])
    T = args.time if args.time else t[-1]
    strain_T = float(np.interp(T, t, st))
    out = dict(run=args.run, time=T, strain=strain_T, inv_eta=strain_T / T / summ["sigma"])
    tr = np.array([float(r["time"]) for r in rows])
    kr = tr <= T + 1e-9
    for key, col in (("energy", "energy_per_particle"), ("pressure", "pressure"), ("contact_number", "contact_number")):
        v = np.array([float(r[col]) for r in rows])[kr]
        out[key] = float(np.trapezoid(v, tr[kr]) / (tr[kr][-1] - tr[kr][0]))
    dt = np.array([float(r["dt"]) for r in rows])[kr]
    out["dt_mean"] = float(np.mean(dt))
    out["steps_est"] = float(T / np.mean(dt))
    out["cost_per_time"] = 2.7 / float(np.mean(dt))
    out["max_speed_max"] = float(max(float(r["max_speed"]) for r, kk in zip(rows, kr) if kk))
    print(json.dumps(out))


def cmd_export(args):
    """The contact network of a state as the reduced-coordinate 2x2 blocks
    T^T K T and the strain column per contact, for host/examples/cg_cost.rs."""
    cfg = read_xyz(args.file)
    s = Disks(cfg, args.sigma)
    q = state_vector(cfg)
    n = s.n
    i, j, rx, ry, r, dij = s.contacts(q)
    gam = q[2 * n]
    vp = -(1.0 - r / dij) / dij
    vpp = 1.0 / (dij * dij)
    ux, uy = rx / r, ry / r
    t = vp / r
    kxx = vpp * ux * ux + t * (1 - ux * ux)
    kxy = (vpp - t) * ux * uy
    kyy = vpp * uy * uy + t * (1 - uy * uy)
    axx, axy, ayy = kxx, kxx * gam + kxy, gam * gam * kxx + 2 * gam * kxy + kyy
    gx, gy = kxx * ry, (gam * kxx + kxy) * ry + vp * ux
    with open(args.out, "w") as fh:
        fh.write("%d %d %.17g %.17g\n" % (n, len(i), gam, float(np.sum(kxx * ry * ry))))
        for k in range(len(i)):
            fh.write("%d %d %.17g %.17g %.17g %.17g %.17g\n" % (i[k], j[k], axx[k], axy[k], ayy[k], gx[k], gy[k]))


# cost of one CG iteration (Hessian-vector product over the contact list, block
# Jacobi, vector operations) in force evaluations, measured by
# host/examples/cg_cost.rs against the program's ROS2 step: 153,000 against
# 571,000 instructions (callgrind, two run lengths subtracted) at N = 1024,
# 0.27 of a ROS2 step; a ROS2 step is 2.7 force evaluations
CG_UNITS_MEASURED = 0.7
ROS2_UNITS = 2.7


def cmd_tables(args):
    """The study's tables, in markdown, from the JSON files under --dir."""
    import glob

    d = args.dir
    def load(path):
        try:
            return json.load(open(path))
        except (OSError, ValueError):
            return None
    print("### The program: stability dt against the accuracy rule\n")
    print("| N | rho | sigma | run | inv_eta | lambda_max | 2/lambda_max | dt (mean) | accuracy-rule dt: median (5%) | ratio | max speed (median) | step error (median, 95%) |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for f in sorted(glob.glob(os.path.join(d, "spec", "series_*.json"))):
        r = load(f)
        if not r:
            continue
        print("| %d | %g | %g | %s | %.4f | %.3f | %.3f | %.3f | %.0f (%.0f) | %.0f | %.2e | %.1e, %.1e |" % (
            r["n"], r["rho"], r["sigma"], os.path.basename(r["run"]), r["inv_eta"] or 0, r["lambda_max"], r["stable_dt"],
            r["dt_mean"], r["acc_dt_median"], r["acc_dt_p05"], r["acc_dt_median"] / r["stable_dt"],
            r["max_speed_median"], r["step_error_median"], r["step_error_p95"]))
    print("\n### Stationarity: the program's runs, segment by segment\n")
    print("| run | time | strain | inv_eta | energy | pressure | contacts |")
    print("|---|---|---|---|---|---|---|")
    for f in sorted(glob.glob(os.path.join(d, "s1e-*", "summary.json"))):
        r = load(f)
        if not r:
            continue
        name = os.path.basename(os.path.dirname(f))
        if r.get("jammed"):
            print("| %s | %.3g | %.3g | jammed | | | |" % (name, r["time"], r["strain"]))
            continue
        print("| %s | %.3g | %.3g | %.4f ± %.4f | %.3e | %.3e | %.3f |" % (
            name, r["time"], r["strain"], r["inv_eta"], r["inv_eta_err"], r["energy"], r["pressure"], r["contacts"]))
    print("\n### The spectrum of Mob H at the end of each run\n")
    dts = ["1", "3", "10", "30", "100"]
    print("| N | rho | sigma | state | lambda_max particles | strain mode (full) | lambda_min | negative | " +
          " | ".join("above 1/dt, dt = %s (cond particles / full)" % k for k in dts) + " |")
    print("|---|---|---|---|---|---|---|---|" + "---|" * len(dts))
    for f in sorted(glob.glob(os.path.join(d, "spec", "s1e-*.json"))):
        r = load(f)
        if not r:
            continue
        p, fu = r["particles"], r["full"]
        name = os.path.basename(f)[:-5]
        rho = name.split("rho")[1].split("_")[0]
        cells = ["%d of %d (%.3g / %.3g)" % (p["above_" + k], p["dim"], p["cond_" + k], fu["cond_" + k]) for k in dts]
        print("| %d | %s | %g | %s | %.3f | %.1f | %.2e | %d | %s |" % (
            r["n"], rho, r["sigma"], name, p["lmax"], fu["lmax"], p["lmin"], p["n_neg"], " | ".join(cells)))
    print("\n### The prototype against the program over the same stretch\n")
    print("| N | rho | sigma | tol | stretch | dt: mean, median (10%%-90%%) | rejected | CG per step | cost per unit time: implicit (CG = 1 / %.1f) | ROS2 dt | ROS2 cost | gain (CG = 1 / %.1f) | inv_eta implicit / ROS2 | energy implicit / ROS2 | pressure | contacts |" % (CG_UNITS_MEASURED, CG_UNITS_MEASURED))
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for f in sorted(glob.glob(os.path.join(d, "proto", "*.json"))):
        if f.endswith(".ref.json"):
            continue
        r = load(f)
        ref = load(f[:-5] + ".ref.json")
        if not r or not ref:
            continue
        import csv

        rows = [x for x in csv.DictReader(open(f[:-5] + ".csv")) if x["accepted"] == "1"]
        dtv = np.array([float(x["dt"]) for x in rows])
        steps = r["accepted"] + r["rejected"]
        c1 = (r["evals"] + r["cg_iters"]) / r["time"]
        c2 = (r["evals"] + CG_UNITS_MEASURED * r["cg_iters"]) / r["time"]
        name = os.path.basename(f)[:-5]
        rho = name.split("rho")[1].split("_")[0].replace("late", " (later)")
        print("| %d | %s | %g | %g%s | %g | %.2f, %.2f (%.2f-%.2f) | %.0f%% | %.1f | %.2f / %.2f | %.3f | %.2f | %.1f / %.1f | %.4f / %.4f | %.4g / %.4g | %.4g / %.4g | %.3f / %.3f |" % (
            r["n"], rho, r["sigma"], r["tol"],
            ("" if r.get("cg_frac", 0.1) == 0.1 else ", CG stops at %g tol/dt" % r["cg_frac"])
            + (", W anticipates contacts" if r.get("anticipate", 0) > 0 else ""),
            r["time"], r["dt_mean"], np.median(dtv), np.percentile(dtv, 10), np.percentile(dtv, 90),
            100.0 * r["rejected"] / steps, r["cg_per_step"], c1, c2, ref["dt_mean"], ref["cost_per_time"],
            ref["cost_per_time"] / c1, ref["cost_per_time"] / c2, r["inv_eta"], ref["inv_eta"], r["energy"], ref["energy"],
            r["pressure"], ref["pressure"], r["contact_number"], ref["contact_number"]))


def cmd_events(args):
    """The largest energy drops of a prototype run (its CSV) and the step
    through them: dt (min, median) and rejections inside each drop against
    the whole stretch."""
    import csv

    rows = list(csv.DictReader(open(args.csv)))
    acc = [r for r in rows if r["accepted"] == "1"]
    t = np.array([float(r["time"]) for r in acc])
    e = np.array([float(r["energy_per_particle"]) for r in acc])
    dt = np.array([float(r["dt"]) for r in acc])
    v = np.array([float(r["max_speed"]) for r in acc])
    rt = np.array([float(r["time"]) for r in rows if r["accepted"] == "0"])
    # drops: from a running maximum to the following minimum, larger than --min of the mean energy
    found = []
    i = 0
    while i < len(e) - 1:
        j = i
        while j + 1 < len(e) and e[j + 1] >= e[j]:
            j += 1
        k = j
        while k + 1 < len(e) and e[k + 1] <= e[k] * (1 + 1e-6):
            k += 1
        if e[j] - e[k] > args.min * e.mean():
            found.append((e[j] - e[k], j, k))
        i = max(k, i + 1)
    found.sort(reverse=True)
    out = dict(csv=args.csv, dt_median=float(np.median(dt)), dt_mean=float(t[-1] / len(t)), speed_median=float(np.median(v)),
               rejected_per_time=len(rt) / t[-1], events=[])
    for d, j, k in found[: args.top]:
        w = (t >= t[j]) & (t <= t[k])
        out["events"].append(dict(t0=float(t[j]), t1=float(t[k]), drop_rel=float(d / e[j]), steps=int(w.sum()),
                                  dt_min=float(dt[w].min()), dt_median=float(np.median(dt[w])),
                                  speed_max=float(v[w].max()), rejected=int(np.sum((rt >= t[j]) & (rt <= t[k])))))
    print(json.dumps(out))


def cmd_worst(args):
    """Which particle carries the largest error estimate of one step (exact
    solves), and its contacts at the start, at the predicted stage and at
    the end: a contact the step makes or breaks shows here."""
    cfg = read_xyz(args.file)
    s = Disks(cfg, args.sigma)
    q = state_vector(cfg)
    n = s.n
    f0, b0, m = s.eval(q)
    speed = np.hypot(f0[0 : 2 * n : 2], f0[1 : 2 * n : 2])
    for dt in args.dt:
        import scipy.sparse.linalg as sla2

        minv = s.mob_blocks(q)
        lu = sla2.splu((minv + (G * dt) * s.hessian(q)).tocsc())
        k1 = lu.solve(b0)
        q1, e = exact_step(s, q, dt)
        ee = np.abs(e[: 2 * n]).reshape(n, 2).max(1)
        p = int(np.argmax(ee))

        def around(qq):
            i, j, rx, ry, r, dij = s.contacts(qq)
            c = (i == p) | (j == p)
            return [(int(a), int(b), float("%.3g" % o)) for a, b, o in zip(i[c], j[c], (1 - r / dij)[c])]

        print(json.dumps(dict(dt=dt, err_max=float(ee.max()), particle=p, speed=float(speed[p]), max_speed=float(speed.max()),
                              contacts_start=around(q), contacts_stage=around(q + dt * k1), contacts_end=around(q1),
                              displacement=float(np.hypot(*(q1 - q)[2 * p : 2 * p + 2])))))


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser("check")
    c.add_argument("file")
    c.add_argument("sigma", type=float)
    c = sub.add_parser("spectrum")
    c.add_argument("file")
    c.add_argument("sigma", type=float)
    c.add_argument("--dt", type=float, nargs="*", default=[0.2, 1, 10, 100, 1000])
    c = sub.add_parser("implicit")
    c.add_argument("file")
    c.add_argument("sigma", type=float)
    c.add_argument("--time", type=float, required=True)
    c.add_argument("--tol", type=float, default=1e-4, help="embedded error tolerance (largest coordinate change)")
    c.add_argument("--rtol", type=float, default=1e-4, help="CG relative residual")
    c.add_argument("--cg-frac", type=float, default=0.0,
                   help="CG stops when |residual| <= cg_frac * tol / dt (each stage's error a fraction of the tolerance); 0: use --rtol")
    c.add_argument("--anticipate", type=float, default=0.0,
                   help="W also holds the pairs within a gap of this times 2 max_speed dt (contacts the step may make)")
    c.add_argument("--dt0", type=float, default=0.2)
    c.add_argument("--dt-max", type=float, default=1e6)
    c.add_argument("--grow", type=float, default=2.0)
    c.add_argument("--precond", choices=["block", "mob"], default="block")
    c.add_argument("--warm", action="store_true", help="start CG from the last accepted step's stages")
    c.add_argument("--wall", type=float, default=600.0, help="stop after this many wall seconds")
    c.add_argument("--out")
    c.add_argument("--save", help="write the last state here (extended XYZ)")
    c = sub.add_parser("localerr")
    c.add_argument("file")
    c.add_argument("sigma", type=float)
    c.add_argument("--dt", type=float, nargs="*", default=[0.25, 1, 4, 16, 64, 256])
    c.add_argument("--m", type=int, default=4)
    c = sub.add_parser("reference")
    c.add_argument("run")
    c.add_argument("--time", type=float)
    c = sub.add_parser("export")
    c.add_argument("file")
    c.add_argument("sigma", type=float)
    c.add_argument("out")
    c = sub.add_parser("tables")
    c.add_argument("--dir", default="/tmp/ij")
    c = sub.add_parser("events")
    c.add_argument("csv")
    c.add_argument("--min", type=float, default=0.02, help="smallest drop, a fraction of the mean energy")
    c.add_argument("--top", type=int, default=5)
    c = sub.add_parser("worst")
    c.add_argument("file")
    c.add_argument("sigma", type=float)
    c.add_argument("--dt", type=float, nargs="*", default=[1, 3.34, 10])
    c = sub.add_parser("series")
    c.add_argument("run")
    c.add_argument("--from", dest="t0", type=float, default=-1.0,
                   help="first time of the window (default: where the strain passes the run's transient)")
    args = p.parse_args()
    {"check": cmd_check, "spectrum": cmd_spectrum, "implicit": cmd_implicit, "localerr": cmd_localerr, "reference": cmd_reference, "export": cmd_export, "tables": cmd_tables, "events": cmd_events, "worst": cmd_worst, "series": cmd_series}[args.cmd](args)


if __name__ == "__main__":
    main()
