"""Bingham Poiseuille flow started from the analytic profile (docs/validation.md, V2 Bingham).

Each fluid row is its own fill with the analytic speed at its centre, so only the difference
to the discrete steady state has to decay (relaxation time about 0.09), not the whole
start-up. Checkpoints every 0.05 show the approach; the plug speed and plug edge at the end
are printed.

    python scripts/bingham_warm.py ACROSS END [OUT [SECTION.KEY=VALUE ...]]
    python scripts/bingham_warm.py 60 0.2        # 37 min on 1 core
"""

import json
import sys
from pathlib import Path

from wcmps.validation.registry import _poiseuille_bingham, bingham_velocity, cases_dir, simulate

across, end = int(sys.argv[1]), float(sys.argv[2])
l0, h = 1.0 / across, 0.5
L = 16 * l0
rows = []
for k in range(across):
    y0 = -h + k * l0
    u = bingham_velocity(h - abs(y0 + 0.5 * l0), G=1.0, h=h, tau=0.2, mu=1.0)
    rows.append(f"{{min=[0.0,{y0:.9f}],max=[{L:.9f},{y0 + l0:.9f}],velocity=[{u:.9f},0.0]}}")
walls = (f"walls=[{{type='box',min=[0.0,-0.75],max=[{L:.9f},-0.5]}},"
         f"{{type='box',min=[0.0,0.5],max=[{L:.9f},0.75]}}]")
out = Path(sys.argv[3] if len(sys.argv) > 3 else f"runs/bingham_{across}_warm")
sim = simulate(cases_dir() / "poiseuille_bingham.toml", out,
               [f"particles.l0={l0:.12g}", f"time.end={end}", f"domain.max=[{L:.9f}, 0.75]",
                "fluid=[" + ",".join(rows) + "]", walls,
                "output.checkpoint_interval=0.05", "output.keep_checkpoints=100", *sys.argv[4:]])
m = _poiseuille_bingham(sim, out, True)
print(json.dumps({k: {kk: v[kk] for kk in ("value", "simulated", "exact")} for k, v in m.items()}
                 | {"steps": sim.model.steps, "wall_time_s": sim.stats["wall_time_s"]}))
