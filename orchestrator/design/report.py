"""What ``nmtf design-pi`` prints: a design's gains, box, margins, poles and verdict."""

from __future__ import annotations

import math

from nmtf_controller.pi_design import OMEGA_MAX, SAMPLING_RULE, Design


def report_lines(d: Design) -> list[str]:
    """Human-readable summary of a design (what ``nmtf design-pi`` prints)."""
    def row(label: str, values, fmt: str = "{:.4g}") -> str:
        return f"{label:22s}" + "  ".join(fmt.format(v) for v in values)

    c = d.check
    lines = [
        f"q_target {[round(math.degrees(v), 3) for v in d.q_target]} deg, dT = {d.sample_period:g} s, {d.coupling}, "
        f"believed payload {d.believed_payload:g} kg",
        f"bandwidth cap          {d.omega_cap:.4g} rad/s = min({OMEGA_MAX:g}, {SAMPLING_RULE:g}/dT); per joint "
        "ratios 0.5, 0.7 or 1",
        row("kp (N m/rad)", d.gains.kp), row("ki_p (N m/(rad s))", d.gains.ki_p), row("ki_v (N m/rad)", d.gains.ki_v),
        row("kd (N m s/rad)", d.gains.kd), row("bandwidth (rad/s)", d.omega), row("b_p (rad)", d.b_p),
        row("b_v (rad/s)", d.b_v),
        row("box torque (N m)", c.box_torque, "{:.1f}") + "   (u_max " + ", ".join(f"{u:g}" for u in c.u_max) + ")",
        row("transient peak (N m)", c.transient_peak, "{:.1f}"),
    ]
    for label, lc in (("believed", c.believed), *(("plant", e) for e in c.extremes)):
        lines.append(f"{label} payload {lc.payload:4.2f} kg: spectral radius {lc.spectral_radius:.5f}, min damping "
                     f"{lc.min_damping:.3f}" + ("" if lc.stable else "  UNSTABLE"))
        for j, m in enumerate(lc.margins or ()):
            lines.append(f"  joint {j + 1}: gain margin {m.gain_down:.3g} .. {m.gain_up:.3g}, phase margin "
                         f"{m.phase_deg:.1f} deg at {m.crossover:.3g} rad/s")
    poles = sorted(c.believed.poles, key=lambda p: -abs(p))
    lines.append("poles (believed)       " + ", ".join(f"{p.real:.4f}{p.imag:+.4f}j" for p in poles))
    if d.verification is not None:
        for p in d.verification.plants:
            lines.append(f"python-control, payload {p.payload:4.2f} kg: spectral radius {p.spectral_radius:.5f}, "
                         f"poles within {p.pole_distance:.1e} of the rule's")
        corners = d.verification.corners
        if corners is not None:
            peak = ", ".join(f"{t:.1f}" for t in corners["peak_torque_N_m"])
            rest = (f"all at rest by {corners['time_to_rest_s']:.3g} s" if corners["at_rest"] else
                    f"NOT all at rest within {corners['duration_s']:.3g} s")
            lines.append(f"nonlinear arm from the box's 64 corners: peak |u| {peak} N m, {rest}")
    lines.extend(d.notes)
    lines.append(d.verdict())
    return lines
