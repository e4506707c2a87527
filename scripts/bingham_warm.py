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

from wcmps.validation.registry import (_poiseuille_bingham, bingham_summary, bingham_warm_start,
                                      cases_dir, simulate)

across, end = int(sys.argv[1]), float(sys.argv[2])
out = Path(sys.argv[3] if len(sys.argv) > 3 else f"runs/bingham_{across}_warm")
sim = simulate(cases_dir() / "poiseuille_bingham.toml", out,
               bingham_warm_start(across, end)
               + ["output.checkpoint_interval=0.05", "output.keep_checkpoints=100", *sys.argv[4:]])
m = _poiseuille_bingham(sim, out, True)
print(json.dumps(bingham_summary(m, sim)))
