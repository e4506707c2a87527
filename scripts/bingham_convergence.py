"""Bingham Poiseuille flow at two spacings to t = 0.6 (docs/validation.md, V2 Bingham).

Writes runs/bingham_<l0>/ and runs/bingham_convergence.json, and prints the plug speed and plug
edge errors. About 25 minutes on 2 cores: python scripts/bingham_convergence.py
"""

import json
from pathlib import Path

from wcmps.validation.registry import _poiseuille_bingham, bingham_summary, cases_dir, simulate

res = {}
for l0, L in ((0.05, 0.8), (0.025, 0.4)):
    out = Path(f"runs/bingham_{l0}")
    ov = [f"particles.l0={l0}", "time.end=0.6", f"domain.max=[{L}, 0.75]",
          f"fluid=[{{min=[0.0,-0.5],max=[{L},0.5]}}]",
          f"walls=[{{type='box',min=[0.0,-0.75],max=[{L},-0.5]}},"
          f"{{type='box',min=[0.0,0.5],max=[{L},0.75]}}]",
          "output.checkpoint_interval=10.0"]
    sim = simulate(cases_dir() / "poiseuille_bingham.toml", out, ov)
    m = _poiseuille_bingham(sim, out, True)
    res[l0] = bingham_summary(m, sim)
    print(l0, json.dumps(res[l0]), flush=True)
Path("runs/bingham_convergence.json").write_text(json.dumps(res, indent=1) + "\n")
