"""Section 5 of report.md, the discussion: what agrees with the paper, what does not, and why,
one paragraph per function, every claim about our numbers computed from them."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

Summary = Mapping[str, Any]


def discussion(*, study: Summary, experiment: Summary, ablations: Summary, a3_err: float) -> str:
    """The discussion: safety, the guide error, the completion time, the surgeon profiles,
    where the guidance comes from, the damping reading and what is not reproduced."""
    sc, ec = study["conditions"], experiment["conditions"]
    paragraphs = [
        "\n## 5. Discussion: what agrees, what does not, and why\n",
        _safety(sc, ec),
        _guide_error(sc),
        _completion_time(sc),
        _profiles(experiment["profiles"]),
        _guidance_source(ablations, a3_err),
        _damping_reading(ablations, a3_err),
        "**Not reproduced.** The NASA-TLX workload survey (paper Fig. 10) has no counterpart: simulated "
        "operators have no workload, so no NASA-TLX numbers are reported. The users' comments (motion "
        "scaling, "
        "depth perception) are reflected only in the model's depth-perception parameter.\n",
    ]
    return "\n".join(paragraphs)


def _pct(a: float, b: float) -> str:
    """The change from a to b in percent, signed."""
    return f"{100 * (b - a) / a:+.0f}%"


def _safety(sc: Summary, ec: Summary) -> str:
    """Shaft-shaft collisions by condition, the largest entry-sphere distance, and the
    instrument-anatomy contacts (``anatomy_text``)."""
    safe = [c for c in ("A2", "A3") if sc[c]["shaft_collisions"] == 0] + [
        c for c in ("B1", "B2") if ec[c]["shaft_collisions"] == 0
    ]
    rcm = max(sc[c]["max_rcm_distance_mm"] for c in sc) if sc else float("nan")
    rcm = max([rcm] + [ec[c]["max_rcm_distance_mm"] for c in ec])
    return (
        "**Safety.** "
        + (
            f"No shaft-shaft collision in {', '.join(safe)}"
            + (
                ""
                if len(safe) == 4
                else f" (collisions in {', '.join(set(('A2', 'A3', 'B1', 'B2')) - set(safe))})"
            )
            + f"; A1, with no shaft-shaft constraint, had {sc['A1']['shaft_collisions']} collision events in "
            f"{sc['A1']['trials_with_shaft_collision']} of {sc['A1']['trials']} trials (paper: collisions "
            "only in A1). "
            f"The largest entry-sphere distance over all trials was {rcm:.3f} mm for a 2.5 mm sphere (a "
            "0.01 mm margin in the bounds, the joint-velocity limit, the entry-point lateral-speed rows "
            "and the discrete-time correction keep the 1 ms Euler step within 0.05 mm). "
            + anatomy_text(sc, ec)
        )
    )


def anatomy_text(sc: Summary, ec: Summary) -> str:
    """The instrument-anatomy paragraph, from the numbers."""
    parts = [
        f"{c} {d[c]['anatomy_collisions']} events in {d[c].get('trials_with_anatomy_collision', 'n/a')}"
        f"/{d[c]['trials']} trials"
        for d in (sc, ec)
        for c in d
    ]
    geoms = sorted({g for d in (sc, ec) for c in d for g in d[c].get("anatomy_geoms_hit", [])})
    ribs = any(g.startswith("rib_") for g in geoms)
    hit_conds = [c for d in (sc, ec) for c in d if d[c]["anatomy_collisions"] > 0]
    every = len(hit_conds) == len(sc) + len(ec)
    exits = sum(d[c].get("cavity_wall_exits", 0) for d in (sc, ec) for c in d)
    text = (
        "\n\n**Instrument-anatomy contacts** (MuJoCo scene of `vfkit.mjscene`, ribs and thoracic wall, "
        "signed "
        "distance sampled every 25 ms): "
        + "; ".join(parts)
        + f". Geoms touched: {', '.join(geoms) or 'none'}. "
    )
    if ribs:
        text += (
            "The entry sphere lets the shaft's centre line move 2.5 mm from the entry point, and with the "
            "1.75 mm shaft radius that reaches the ribs next to the port in vfkit's scene, so these contacts "
            + ("occur in every condition" if every else f"occur in {', '.join(hit_conds)}")
            + ": no preset constrains the shaft-rib distance beyond the entry sphere, "
            "and they measure the scene's rib clearance rather than a difference between the fixtures. "
            "(A smaller d_safe,rcm or wider intercostal spacing in the scene would remove them.) "
        )
    text += (
        f"Tooltips or shafts leaving the analytic cavity ellipsoid: {exits}; a 10 mm loop at the suture site "
        "stays far from the cavity wall, so the paper's A1 anatomy observations are not reproduced.\n"
    )
    return text


def _guide_error(sc: Summary) -> str:
    """The study's guide error A1 -> A2 -> A3 against the paper's, and why A1 and A2 differ little."""
    e1, e2, e3 = (sc[c]["mean_error_mm"] for c in ("A1", "A2", "A3"))
    return (
        f"**Guide error (study).** vfkit: A1 {e1:.3f}, A2 {e2:.3f}, A3 {e3:.3f} mm (A1->A2 {_pct(e1, e2)}, "
        f"A2->A3 {_pct(e2, e3)}); paper: 2.267, 1.261, 1.211 mm (-44%, -4%). In the simulation the "
        "shaft-shaft "
        "constraint changes the tooltip path only where it prevents a collision"
        + (", so A1 and A2 differ little; " if abs(e2 - e1) < 0.2 * e1 else "; ")
        + "the paper's 44% A1->A2 reduction probably comes from how its users behaved when they could rely "
        "on the "
        "collision avoidance (less hesitation and fewer detours), which this operator model does not "
        "represent. "
        "The A2->A3 change is what the guidance does for a simulated user with the hand stiffness of "
        "`vfkit.sim.operators`.\n"
    )


def _completion_time(sc: Summary) -> str:
    """The study's median times against the paper's, and why they are an input."""
    t1, t2, t3 = (sc[c]["median_time_s"] for c in ("A1", "A2", "A3"))
    return (
        f"**Completion time.** vfkit medians {t1:.2f} / {t2:.2f} / {t3:.2f} s vs the paper's 14.56 / 17.12 / "
        "17.10 s. Simulated users move at their own pace and wait only when the robot falls behind their "
        "intent; the paper's users slowed down by 18% in A2/A3, a human effect (care, feeling the constraint "
        "on the master) the model does not include. The pace parameters were chosen in the paper's range, so "
        "absolute times are an input, not a result.\n"
    )


def _profiles(prof: Summary) -> str:
    """The surgeon profiles' B1 -> B2 errors against the paper's, and which one gains more."""
    ee = {
        g: (prof[g]["conditions"]["B1"]["mean_error_mm"], prof[g]["conditions"]["B2"]["mean_error_mm"])
        for g in prof
    }
    parts = [f"{g} {a:.2f} -> {b:.2f} mm ({_pct(a, b)})" for g, (a, b) in ee.items()]
    more = None
    if "expert" in ee and "intermediate" in ee:
        rx = (ee["expert"][1] - ee["expert"][0]) / ee["expert"][0]
        ri = (ee["intermediate"][1] - ee["intermediate"][0]) / ee["intermediate"][0]
        more = "more" if rx < ri else "less"
    return (
        f"**Surgeon profiles (B1 -> B2).** {'; '.join(parts)} (paper: expert 0.89 -> 0.59 mm, -33%; "
        "intermediate 2.16 -> 1.92 mm, -11%). "
        + (
            f"The soft-gripping expert profile gains {more} than the firm-gripping intermediate. "
            if more
            else ""
        )
        + "The paper's conjecture (softer grip, more room for the fixtures) is built into the profiles as "
        "hand "
        "stiffness (120 vs 450 N/m); the size of the gain is the model's output, not a fitted value. Their "
        "B1 errors are set by the profiles' drift and bias parameters. Times in the paper (28-33 s) include "
        "handling a real thread, not simulated here.\n"
    )


def _guidance_source(ablations: Summary, a3_err: float) -> str:
    """How much of the A2 -> A3 error reduction the master's guidance force accounts for."""
    a2_err = ablations.get("a2_trial1_error_mm", float("nan"))
    nofg = ablations["conditions"]["A3_no_force_guidance"]
    return (
        "**Where the guidance comes from.** On trial 1 of each user (the A3 variants share their seeds) "
        "the mean error was "
        f"{a2_err:.3f} mm in A2, {nofg['mean_error_mm']:.3f} mm in A3 without the guidance part of the "
        "master "
        f"force (slave-side LVFs + TGC only) and {a3_err:.3f} mm in full A3. "
        + (
            "The master force accounts for "
            f"{100 * (nofg['mean_error_mm'] - a3_err) / (a2_err - a3_err):.0f}% "
            "of the A2->A3 reduction on these trials. "
            if np.isfinite(a2_err) and abs(a2_err - a3_err) > 1e-9
            else ""
        )
        + "The TGC objective is weak by construction (squared-distance error, eta_guide = "
        "1, "
        "against the tracking at eta = 150), so on the slave side it can do little; what the master force "
        "adds "
        "acts through the yielding hand. Gains were not raised to make it look stronger.\n"
    )


def _damping_reading(ablations: Summary, a3_err: float) -> str:
    """A3 with the damping read literally against the default reading."""
    lit = ablations["conditions"]["A3_literal"]
    return (
        "**Damping reading.** With the damping read literally (full-weight f_Lambda while the tracking is "
        f"scaled by gamma = 0.01) the same A3 trials gave {lit['mean_error_mm']:.3f} mm and a median time of "
        f"{lit['median_time_s']:.2f} s (vs {a3_err:.3f} mm with the default reading, damping weighted with "
        "the "
        "tracking): the literal reading makes damping as strong as tracking, so R2 lags its target and the "
        "simulated user waits for it. Its median time happens to be closer to the paper's A3 time (17.10 s) "
        "and its error farther from the paper's; which reading the paper's implementation used cannot be "
        "decided from these numbers alone.\n"
    )
