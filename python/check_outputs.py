#!/usr/bin/env python3
"""Check a shearjam run directory with the real third-party readers.

Usage: python3 check_outputs.py RUN_DIR [--radii 0.5,0.7] [--xyz final.xyz] [--gsd trajectory.gsd]

Opens RUN_DIR/final.xyz with ASE (``ase.io.read``) and RUN_DIR/trajectory.gsd with
``gsd.hoomd.open`` (C reader) and ``gsd.pygsd`` (pure-Python reader), and checks the
conventions of shearjam's writers (host/src/io/gsd/ and host/src/io/xyz.rs):

* extXYZ: ASE ``cell[1, 0] == gamma * Ly`` (gamma from the comment line's
  ``gamma=``), ``arrays["radius"]`` within the configured radii, ``pbc`` = T T F,
  species H/He matching ``type_id`` 0/1, and the ``reduced`` column consistent with
  the lab positions.
* GSD: at least one frame; per frame ``configuration.dimensions == 2``, ``box[2] == 0``,
  ``box[3]`` equal to ``log['shear/strain_working']`` to float32 precision, positions
  inside the centred box, ``particles.diameter == 2 * radius``, types ``A``/``B``,
  ``Frame.validate()``; the pure-Python reader returns the same data.
* Both: when the last GSD frame and final.xyz have the same total strain, their
  positions agree up to the centring shift and a lattice translation (float32
  precision).

Prints one ``OK``/``FAIL``/``SKIP`` line per check and a final ``N passed, N failed``
line; exits 1 if any check failed. Needs only numpy, ase and gsd.
"""

import argparse
import shlex
import sys
from pathlib import Path

import ase.io
import gsd.hoomd
import gsd.pygsd
import numpy as np

F32_EPS = float(np.finfo(np.float32).eps)


class Checker:
    """Collects check results and prints one line per check."""

    def __init__(self):
        self.passed = 0
        self.failed = 0

    def check(self, name, ok, detail=''):
        if ok:
            self.passed += 1
            print(f'OK   {name}')
        else:
            self.failed += 1
            print(f'FAIL {name}' + (f': {detail}' if detail else ''))
        return ok

    def run(self, name, fn):
        """Run fn() -> (ok, detail); an exception counts as a failure."""
        try:
            ok, detail = fn()
        except Exception as exc:  # noqa: BLE001 - report any reader failure
            ok, detail = False, f'{type(exc).__name__}: {exc}'
        return self.check(name, ok, detail)

    def skip(self, name, why):
        print(f'SKIP {name}: {why}')


def comment_keys(path):
    """Key/value pairs of the second line of an extXYZ file (quotes honoured)."""
    with open(path, encoding='utf-8') as f:
        f.readline()
        line = f.readline()
    out = {}
    for tok in shlex.split(line):
        key, sep, value = tok.partition('=')
        out[key] = value if sep else True
    return out


def lattice_residual(d, lx, ly, tilt):
    """Residual of displacement rows d (N x 2) after removing the nearest lattice
    vector of the sheared lattice a1 = (lx, 0), a2 = (tilt, ly)."""
    ky = np.round(d[:, 1] / ly)
    dx = d[:, 0] - ky * tilt
    kx = np.round(dx / lx)
    return np.stack([dx - kx * lx, d[:, 1] - ky * ly], axis=1)


def check_xyz(c, path, radii):
    """Checks final.xyz with ASE; returns a dict of its data for later checks."""
    atoms = ase.io.read(path, format='extxyz')
    keys = comment_keys(path)
    gamma = float(keys['gamma'])
    lx, ly = float(keys['Lx']), float(keys['Ly'])
    cell = np.asarray(atoms.cell)
    c.check(
        'xyz: ASE cell[1,0] == gamma*Ly',
        cell[1, 0] == gamma * ly,
        f'cell[1,0]={cell[1, 0]!r}, gamma*Ly={gamma * ly!r}',
    )
    c.check(
        'xyz: ASE cell[0,0] == Lx and cell[1,1] == Ly',
        cell[0, 0] == lx and cell[1, 1] == ly,
        f'cell={cell.tolist()}',
    )
    c.check(
        'xyz: ASE info gamma/strain/step round-trip the comment line',
        atoms.info.get('gamma') == gamma
        and atoms.info.get('strain') == float(keys['strain'])
        and atoms.info.get('step') == int(keys['step']),
        f'info={ {k: atoms.info.get(k) for k in ("gamma", "strain", "step")} }',
    )
    radius = np.asarray(atoms.arrays.get('radius', []), dtype=float)
    c.check(
        f'xyz: arrays["radius"] in {sorted(radii)}',
        len(radius) == len(atoms) and bool(np.isin(radius, list(radii)).all()),
        f'radii found: {sorted(set(radius.tolist()))[:6]}',
    )
    c.check(
        'xyz: pbc == (T, T, F)',
        list(atoms.pbc) == [True, True, False],
        f'pbc={atoms.pbc}',
    )
    type_id = np.asarray(atoms.arrays.get('type_id', []))
    symbols = np.array(atoms.get_chemical_symbols())
    c.check(
        'xyz: species H/He match type_id 0/1',
        len(type_id) == len(atoms)
        and bool((symbols == np.where(type_id == 0, 'H', 'He')).all()),
    )
    pos = atoms.get_positions()
    reduced = atoms.arrays.get('reduced')
    if reduced is None:
        c.skip('xyz: reduced column matches positions', 'no reduced column')
    else:
        lab = np.stack([reduced[:, 0] + gamma * reduced[:, 1], reduced[:, 1]], axis=1)
        err = np.abs(lab - pos[:, :2]).max() if len(pos) else 0.0
        c.check(
            'xyz: reduced column matches positions (x + gamma*y, y)',
            err <= 1e-12 * (lx + ly) and bool((pos[:, 2] == 0).all()),
            f'max deviation {err:g}',
        )
    return {
        'gamma': gamma,
        'lx': lx,
        'ly': ly,
        'strain': float(keys['strain']),
        'step': int(keys['step']),
        'radius': radius,
        'pos': pos[:, :2],
    }


def frame_data(frame):
    return (
        frame.configuration.step,
        np.asarray(frame.configuration.box, dtype=np.float64),
        np.asarray(frame.particles.position, dtype=np.float64),
        np.asarray(frame.particles.diameter, dtype=np.float64),
        list(frame.particles.types),
        np.asarray(frame.particles.typeid),
    )


def check_gsd(c, path, radii, xyz):
    """Checks trajectory.gsd with gsd.hoomd and gsd.pygsd; returns the last frame."""
    bad = {k: [] for k in ('dims', 'tilt', 'box', 'inside', 'diam', 'types', 'valid')}
    with gsd.hoomd.open(path, 'r') as traj:
        n = len(traj)
        c.check('gsd: len >= 1', n >= 1, f'len={n}')
        last = traj[n - 1] if n else None
        for i in range(n):  # one frame in memory at a time
            check_frame(i, traj[i], i == n - 1, radii, xyz, bad)
    c.check('gsd: configuration.dimensions == 2 (every frame)', not bad['dims'], f'frames {bad["dims"]}')
    c.check(
        "gsd: box[3] == log['shear/strain_working'] to f32 (every frame)",
        not bad['tilt'],
        f'frames {bad["tilt"]}',
    )
    c.check('gsd: box[2] == 0 (2D), xz == yz == 0 (every frame)', not bad['box'], f'frames {bad["box"]}')
    c.check('gsd: positions inside the centred box, z == 0 (every frame)', not bad['inside'], f'frames {bad["inside"]}')
    c.check(
        'gsd: particles.diameter == 2*radius (configured radii; final.xyz radii for the last frame)',
        not bad['diam'],
        f'frames {bad["diam"]}',
    )
    c.check('gsd: types == [A, B] and typeid follows diameter (every frame)', not bad['types'], f'frames {bad["types"]}')
    c.check('gsd: Frame.validate() passes (every frame)', not bad['valid'], f'frames {bad["valid"]}')

    def same_with_pygsd():
        with open(path, 'rb') as f, gsd.hoomd.open(path, 'r') as ctraj:
            traj = gsd.hoomd.HOOMDTrajectory(gsd.pygsd.GSDFile(f))
            if len(traj) != len(ctraj):
                return False, f'pygsd len={len(traj)} vs {len(ctraj)}'
            for i in range(len(traj)):
                a, b = frame_data(traj[i]), frame_data(ctraj[i])
                for u, v in zip(a, b):
                    if not np.array_equal(np.asarray(u), np.asarray(v)):
                        return False, f'frame {i} differs'
        return True, ''

    c.run('gsd: gsd.pygsd (pure Python) reads the same frames', same_with_pygsd)
    return last


def check_frame(i, fr, is_last, radii, xyz, bad):
    """Per-frame GSD checks; appends i to the lists in bad that fail."""
    if fr.configuration.dimensions != 2:
        bad['dims'].append(i)
    box = np.asarray(fr.configuration.box, dtype=np.float64)
    working = fr.log.get('shear/strain_working')
    if working is None or np.float32(box[3]) != np.float32(np.asarray(working).item()):
        bad['tilt'].append(i)
    if box[2] != 0 or box[4] != 0 or box[5] != 0:
        bad['box'].append(i)
    pos = np.asarray(fr.particles.position, dtype=np.float64)
    if len(pos):
        lx, ly, xy = box[0], box[1], box[3]
        fy = pos[:, 1] / ly + 0.5
        fx = (pos[:, 0] - xy * pos[:, 1]) / lx + 0.5
        tol = 8 * F32_EPS * (1 + abs(xy) * ly / lx)
        if not (
            (fx >= -tol).all() and (fx < 1 + tol).all() and (fy >= 0).all() and (fy < 1).all()
        ):
            bad['inside'].append(i)
        if (pos[:, 2] != 0).any():
            bad['inside'].append(i)
    # Diameters are float32: compare with float32(2 r), never with r in float64.
    diam = np.asarray(fr.particles.diameter, dtype=np.float32)
    if radii and not np.isin(diam, np.float32([2 * r for r in radii])).all():
        bad['diam'].append(i)
    if is_last and len(xyz.get('radius', [])) == len(diam):
        if not (np.float32(2 * xyz['radius']) == diam).all():
            bad['diam'].append(i)
    types = list(fr.particles.types)
    typeid = np.asarray(fr.particles.typeid)
    # Type A = small: radius below the mean of the smallest and largest radius.
    expect = np.zeros(len(diam), dtype=int)
    if len(diam) and diam.min() < diam.max():
        expect = np.where(diam < 0.5 * (diam.min() + diam.max()), 0, 1)
    if types != ['A', 'B'] or not (typeid == expect).all():
        bad['types'].append(i)
    try:
        fr.validate()
    except Exception:  # noqa: BLE001
        bad['valid'].append(i)


def compare_last(c, last, xyz):
    name = 'gsd last frame vs final.xyz: positions equal up to centring + lattice translation'
    strain = last.log.get('shear/strain_total')
    strain = None if strain is None else float(np.asarray(strain).item())
    if strain != xyz['strain']:
        c.skip(name, f'strains differ (gsd {strain}, xyz {xyz["strain"]})')
        return
    box = np.asarray(last.configuration.box, dtype=np.float64)
    lx, ly, gamma = xyz['lx'], xyz['ly'], xyz['gamma']
    c.check(
        'gsd last frame vs final.xyz: box and step agree',
        np.float32(lx) == np.float32(box[0])
        and np.float32(ly) == np.float32(box[1])
        and np.float32(gamma) == np.float32(box[3])
        and int(last.configuration.step) == xyz['step'],
        f'gsd box {box.tolist()} step {last.configuration.step}; xyz Lx={lx} Ly={ly} gamma={gamma} step={xyz["step"]}',
    )
    pos = np.asarray(last.particles.position, dtype=np.float64)[:, :2]
    if len(pos) != len(xyz['pos']):
        c.check(name, False, f'N differs: {len(pos)} vs {len(xyz["pos"])}')
        return
    # The file's frame is centred on the box centre moving with the total
    # strain: (Lx/2 + strain Ly/2, Ly/2), the same lattice point as
    # Lx/2 + gamma Ly/2 + remaps Lx/2.
    shift = np.array([lx / 2 + strain * ly / 2, ly / 2])
    res = lattice_residual(pos - (xyz['pos'] - shift), lx, ly, gamma * ly)
    err = np.abs(res).max() if len(res) else 0.0
    tol = 8 * F32_EPS * (lx + ly) * (1 + abs(gamma))
    c.check(name, err <= tol, f'max residual {err:g} > {tol:g}')


def check_unwrapped(c, path):
    """particles/image and particles/velocity in every frame; positions unwrapped
    with the image counts and each frame's box vectors move continuously: between
    frames, after the affine part (strain change times the mean height) is taken
    off, no particle moves a quarter of the box, across remaps too."""
    with gsd.hoomd.open(path, 'r') as traj:
        n = len(traj)
        missing, jumps, prev = [], [], None
        worst = 0.0
        for i in range(n):
            fr = traj[i]
            box = np.asarray(fr.configuration.box, dtype=np.float64)
            pos = np.asarray(fr.particles.position, dtype=np.float64)
            img = np.asarray(fr.particles.image, dtype=np.float64)
            vel = np.asarray(fr.particles.velocity, dtype=np.float64)
            if img.shape != pos.shape or vel.shape != pos.shape or not np.isfinite(vel).all():
                missing.append(i)
                prev = None
                continue
            lx, ly, xy = box[0], box[1], box[3]
            un = pos[:, :2] + img[:, :1] * np.array([lx, 0.0]) + img[:, 1:2] * np.array([xy * ly, ly])
            strain = float(np.asarray(fr.log['shear/strain_total']).item())
            if prev is not None:
                p_un, p_strain = prev
                d = un - p_un
                d[:, 0] -= (strain - p_strain) * 0.5 * (un[:, 1] + p_un[:, 1])
                step = float(np.abs(d).max()) if len(d) else 0.0
                worst = max(worst, step)
                if step > 0.25 * min(lx, ly):
                    jumps.append(i)
            prev = (un, strain)
    c.check(
        'gsd: particles/image and particles/velocity N x 3 (every frame)',
        not missing,
        f'frames {missing}',
    )
    c.check(
        'gsd: unwrapped positions continuous between frames (non-affine step < Lmin/4)',
        not jumps,
        f'frames {jumps}, largest non-affine step {worst:g}',
    )


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('run_dir', type=Path)
    ap.add_argument('--radii', default='0.5,0.7', help='allowed radii, comma-separated')
    ap.add_argument('--xyz', default='final.xyz', help='extXYZ file name inside RUN_DIR')
    ap.add_argument('--gsd', default='trajectory.gsd', help='GSD file name inside RUN_DIR')
    args = ap.parse_args(argv)
    radii = {float(r) for r in args.radii.split(',') if r}
    c = Checker()
    xyz_path = args.run_dir / args.xyz
    gsd_path = args.run_dir / args.gsd

    xyz = {}
    if c.check(f'{args.xyz} exists', xyz_path.is_file(), str(xyz_path)):
        try:
            xyz = check_xyz(c, xyz_path, radii)
        except Exception as exc:  # noqa: BLE001
            c.check('xyz: readable by ase.io.read', False, f'{type(exc).__name__}: {exc}')
    last = None
    if c.check(f'{args.gsd} exists', gsd_path.is_file(), str(gsd_path)):
        try:
            last = check_gsd(c, gsd_path, radii, xyz)
        except Exception as exc:  # noqa: BLE001
            c.check('gsd: readable by gsd.hoomd.open', False, f'{type(exc).__name__}: {exc}')
    if xyz and last is not None:
        compare_last(c, last, xyz)
    if last is not None:
        try:
            check_unwrapped(c, gsd_path)
        except Exception as exc:  # noqa: BLE001
            c.check('gsd: unwrapped positions', False, f'{type(exc).__name__}: {exc}')

    print(f'{c.passed} passed, {c.failed} failed')
    return 1 if c.failed else 0


if __name__ == '__main__':
    sys.exit(main())
