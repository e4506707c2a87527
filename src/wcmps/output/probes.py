"""Point probes sampled during a run: wall pressure, water level and surge front."""

from __future__ import annotations

import numpy as np

from ..kernel import weight_np
from ..neighbors import largest_body
from ..particles import FLUID, SEDIMENT, WATER

# Particles at rest sit l0 apart and √2 l0 across a diagonal; 1.5 l0 joins a compressed or
# disordered body and no particle a clear gap away from it.
FRONT_LINK = 1.5


class Probes:
    """Samples the probes of ``case.output`` from a model; rows are (time, values...)."""

    def __init__(self, model):
        out = model.case.output
        self.model = model
        self.pressure = out.pressure_probes
        self.level = out.level_probes
        self.front = out.front
        self.columns = (["time"] + [f"p_{p.name}" for p in self.pressure]
                        + [f"h_{p.name}" for p in self.level]
                        + [f"bed_{p.name}" for p in out.bed_probes] + (["front"] if self.front else [])
                        + (["kinetic_energy"] if out.energy else [])
                        + (["u_max_water", "u_max_sediment"] if out.phase_speeds else []))
        # with open boundaries, the accounting (§14.3) as it goes: discharges in and out
        # over any window are differences of these counts (× l0^dim / Δt)
        self.phases = (("water", "sediment") if model.case.materials.sediment is not None
                       else ("water",)) if model.open and out.accounting else ()
        self.columns += [f"{c}_{ph}" for ph in self.phases
                         for c in ("entered", "left", "removed", "present")]
        self.energy = out.energy
        self.bed = out.bed_probes
        self.rows: list[list[float]] = []

    @property
    def active(self) -> bool:
        return len(self.columns) > 1

    def sample(self) -> None:
        m = self.model
        P = m.particles
        f = P.kind == FLUID
        x, p, rho = P.x[f], P.p[f], P.rho[f]
        row = [m.time]
        for pr in self.pressure:
            # Same formula as a wall particle (method.md §13.2), at the sensor point.
            r = x - np.asarray(pr.position)
            w = weight_np(np.sqrt((r**2).sum(1)), m.re)
            sw = w.sum()
            val = ((p - rho * (r @ m.g[: m.dim])) * w).sum() / sw if sw > 0 else 0.0
            row.append(max(val, 0.0))
        for lv in self.level:
            # Water depth = volume of the fluid in a band 2 l0 wide around the probe line,
            # over the band's cross-section: insensitive to spray above the surface.
            band = np.abs(x[:, 0] - lv.x) < m.l0
            if m.dim == 3:
                band &= np.abs(x[:, 1] - lv.y) < m.l0
            z = x[band, -1]
            z = z[z >= lv.floor]
            if lv.method == "top":
                row.append(float(z.max() + 0.5 * m.l0 - lv.floor) if len(z) else 0.0)
            else:
                row.append(len(z) * m.l0 ** m.dim / (2 * m.l0) ** (m.dim - 1))
        if self.bed:
            bed = f & (P.phase == SEDIMENT) & (P.conc > 0.5)
            xb = P.x[bed]
        for bp in self.bed:
            hw = m.l0 if bp.half_width is None else bp.half_width
            band = np.abs(xb[:, 0] - bp.x) < hw
            if m.dim == 3:
                band &= np.abs(xb[:, 1] - bp.y) < hw
            row.append(float(xb[band, -1].max() + 0.5 * m.l0) if band.any() else float("nan"))
        if self.front:
            row.append(self.front_x())
        if self.energy:
            row.append(m.kinetic_energy())
        if m.case.output.phase_speeds:
            speed = np.sqrt((P.u[f] ** 2).sum(1))
            for ph in (WATER, SEDIMENT):
                s = speed[P.phase[f] == ph]
                row.append(float(s.max()) if len(s) else 0.0)
        if self.phases:
            acc = m.accounting()
            row += [acc[ph][c] for ph in self.phases
                    for c in ("entered", "left", "removed", "present")]
        self.rows.append(row)

    def front_x(self) -> float:
        """The water's front (the sediment's in a dry granular case): the foremost particle
        with n > n0/2 of the body, the largest set of the phase's particles joined by gaps
        below ``FRONT_LINK`` l0, so that a drop thrown ahead or a lone grain on the floor
        (which the wall particles alone give about 0.6 n0) is not taken for the front."""
        m = self.model
        P = m.particles
        f = P.kind == FLUID
        x = P.x[f]
        water = P.phase[f] == WATER
        ph = water if water.any() else np.ones_like(water)
        body = np.zeros_like(ph)
        body[ph] = largest_body(x[ph], FRONT_LINK * m.l0)
        dense = body & (P.nd[f] > 0.5 * m.n0)
        return float(x[dense, 0].max() + 0.5 * m.l0) if dense.any() else float("nan")

    def array(self) -> np.ndarray:
        return np.asarray(self.rows, float).reshape(-1, len(self.columns))

    def csv(self) -> str:
        lines = [",".join(self.columns)]
        lines += [",".join(f"{v:.9g}" for v in r) for r in self.rows]
        return "\n".join(lines) + "\n"
