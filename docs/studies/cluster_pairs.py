"""Pair efficiency of cluster-pair layouts on a sheared packing (a shearjam
final.xyz): 4-particle clusters made as GROMACS makes them (strips of a
width that gives square clusters, particles sorted by y within a strip,
consecutive groups of 4), the tightest cluster-pair list (a cluster pair is
kept if any of its 16 pairs is within that pair's contact distance + 0.3),
and the efficiency = useful pairs / computed pairs of that half cluster-pair
list (each cluster pair once: 16 pairs, 6 on the diagonal).

Measured on 2026-12-18 (numpy only):

    shearjam run --quiet --out r4096 --set n=4096 --set rho=0.84 \
        --set ensemble=rate --set rate=1e-3 --set strain=0.5 --set transient=0.1
    python docs/studies/cluster_pairs.py r4096/final.xyz

    clusters of 4: 3.9 cluster pairs per cluster, efficiency 0.199,
                   13.3 computed pairs per particle (2.65 useful)
    clusters of 8: efficiency 0.096, 27.4 computed pairs per particle

So a 4 x 4 cluster-pair kernel would compute five times the pair terms of
the half list. A full list in rows, which computes each pair twice (2.4 times
the half list's terms, padding included), measured 1.6-1.7 times slower per
step than the half list on this machine (the README's "Why it is this
fast"); the cluster-pair kernel was not built."""
import sys, re, numpy as np
path = sys.argv[1]
with open(path) as f:
    n = int(f.readline()); hdr = f.readline()
    cols = [f.readline().split() for _ in range(n)]
props = re.search(r'Properties=(\S+)', hdr).group(1).split(':')
names = props[0::3]; counts = [int(c) for c in props[2::3]]
idx = {}; k = 0
for nm, c in zip(names, counts):
    idx[nm] = (k, c); k += c
def col(nm, j=0):
    a, c = idx[nm]; return np.array([float(r[a + j]) for r in cols])
lat = np.array(re.search(r'Lattice="([^"]+)"', hdr).group(1).split(), float).reshape(3, 3)
lx, ly = lat[0, 0], lat[1, 1]
gamma = float(re.search(r'gamma=(\S+)', hdr).group(1))
# reduced coordinates: x_red = x_lab - gamma y
x, y = col('pos', 0), col('pos', 1)
r = col('radius')
xr = np.mod(x - gamma * y, lx); yr = np.mod(y, ly)
def pairs_within(skin=0.3):
    # brute force by cells of reduced coordinates (N up to ~20000)
    out_i, out_j = [], []
    for i in range(n):
        dy = yr[i + 1:] - yr[i]; dy -= ly * np.round(dy / ly)
        dx = xr[i + 1:] - xr[i] + gamma * dy; dx -= lx * np.round(dx / lx)
        # lab separation: (dx, dy) with dx already the lab x difference
        d = r[i] + r[i + 1:] + skin
        m = dx * dx + dy * dy < d * d
        js = np.nonzero(m)[0] + i + 1
        out_i.extend([i] * len(js)); out_j.extend(js)
    return np.array(out_i), np.array(out_j)
pi, pj = pairs_within()
npairs = len(pi)
density = n / (lx * ly)
for csize in (4, 8):
    side = np.sqrt(csize / density)
    nstrip = max(1, int(round(lx / side)))
    strip = np.minimum((xr / lx * nstrip).astype(int), nstrip - 1)
    order = np.lexsort((yr, strip))
    cluster = np.empty(n, int)
    c = 0
    for s in range(nstrip):
        members = order[strip[order] == s]
        for k in range(0, len(members), csize):
            cluster[members[k:k + csize]] = c; c += 1
    nclusters = c
    ci, cj = cluster[pi], cluster[pj]
    a, b = np.minimum(ci, cj), np.maximum(ci, cj)
    cp = set(zip(a.tolist(), b.tolist()))
    diag = sum(1 for p in cp if p[0] == p[1])
    off = len(cp) - diag
    computed_half = off * csize * csize + diag * csize * (csize - 1) // 2
    print(f"N={n} rho={np.pi*np.sum(r*r)/(lx*ly):.3f} pairs/particle={npairs/n:.2f} "
          f"clusters of {csize}: {nclusters}, cluster pairs {len(cp)} "
          f"({len(cp)/nclusters:.1f} per cluster); half-list efficiency {npairs/computed_half:.3f}, "
          f"computed pairs per particle {computed_half/n:.1f}")
