"""Markdown table of the full-pipeline evaluations side by side (eval/pipeline_<cat>[_<rule>].json).

    .venv/bin/python tools/pipeline_eval_table.py [--eval eval]

One column per evaluation file found: the default rule (``pipeline_<cat>.json``, the pipeline's
``theta_choice="phase"``, ``refine=1``, ``integrator="rosw"``) and any kept runs of the other
settings (``_offset``: the default before the Gauss-Newton refinement, 2026-12-21;
``_31cycle_offset``: walking, the 31-cycle model before the SQP 5/1/2 refit, offset refinement;
``_dp5``: the same with the DP5 integrator and the earlier NRSfM-score guard of the
refinement, 2026-12-20; ``_refine0``: the per-phase choice without rest-angle refinement, DP5;
``_best``, ``_first``; ``_8th_session``: the eighth session's full runs (at 80ac28e), the last
before the per-phase lookahead; ``_4th_session``: lifting, the fourth session's full run, the last with
the Theta fits to the lifts' own mocap for E_lv, which later runs skip with ``--no-mocap-fit``).
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path


def _g(d, *keys):
    for k in keys:
        if not isinstance(d, dict) or k not in d:
            return None
        d = d[k]
    return d


def _f(x, nd=3, unit=""):
    return "-" if x is None else f"{x:.{nd}f}{unit}"


def rows(r: dict) -> list:
    st, mv = r.get("static", {}), r.get("moving", {})
    rob = _g(r, "robustness", "final") or {}
    out = [
        ("held-out sequences (static runs failed)",
         f"{len(r.get('per_sequence', []))} ({_g(st, 'n_failed')})"),
        ("final 3D error, paper metric, static (m)", _f(_g(st, "final", "paper", "mean"))),
        ("final MPJPE, static (m)", _f(_g(st, "final", "mpjpe", "mean"))),
        ("NRSfM 3D error, paper metric, static (m)", _f(_g(st, "nrsfm", "paper", "mean"))),
        ("NRSfM MPJPE, static (m)", _f(_g(st, "nrsfm", "mpjpe", "mean"))),
        ("final 3D error, moving cameras (m)", _f(_g(mv, "final", "paper", "mean"))),
        ("bone-length std after physics, max (m)", _f(_g(st, "bone_std", "final_max_m", "mean"), 6)),
        ("bone-length std NRSfM, mean (m)", _f(_g(st, "bone_std", "nrsfm_mean_m", "mean"), 4)),
        ("heel penetration, deepest per run, mean (m)",
         _f(_g(st, "feet", "heel_penetration_max_m", "mean"), 4)),
        ("foot sliding final / NRSfM / truth (m/s)",
         " / ".join(_f(_g(st, "feet", k, "mean")) for k in
                    ("final_sliding_m_s", "nrsfm_sliding_m_s", "truth_sliding_m_s"))),
        ("camera path, moving: position (m) / angle (deg)",
         f"{_f(_g(mv, 'camera', 'position_m', 'mean'), 2)} / "
         f"{_f(_g(mv, 'camera', 'angle_deg', 'mean'), 1)} ({_g(mv, 'camera', 'n_paths')} paths)"),
        ("final error at 20 % noise / noise-free", _f(rob.get("noise_20pct_ratio"), 2)),
        ("stable (within 20 %) up to noise / occlusion",
         f"{rob.get('noise_stable_up_to')} / {rob.get('occlusion_stable_up_to')}"),
        ("inference, 100 frames, CPU s (k-NN + simulation)",
         f"{_f(_g(r, 'timing', 'cpu_s', 'total'), 2)} "
         f"({_f(_g(r, 'timing', 'knn_plus_simulation_cpu_s'), 2)})"),
    ]
    s1 = r.get("subject01")
    if s1:
        ag = s1.get("agreement", {})
        for k in ("knee_r", "knee_l", "hip_r", "ankle_r"):
            out.append((f"subject01 {k} torque r / RMSE (N m/kg)",
                        f"{_f(_g(ag, k, 'r', 'mean'), 2)} / {_f(_g(ag, k, 'rmse', 'mean'), 2)}"))
        for k in ("vgrf_r", "vgrf_l"):
            if k in ag:
                out.append((f"subject01 {k} r / RMSE (% BW)",
                            f"{_f(_g(ag, k, 'r', 'mean'), 2)} / {_f(_g(ag, k, 'rmse', 'mean'), 1)}"))
    gm = _g(r, "effort", "group_means")
    if gm:
        for k in ("monocular", "mocap_fit", "mocap_id"):
            if k in gm:
                out.append((f"E_lv bent-back / bent-knees, {k.replace('_', ' ')}",
                            _f(gm[k].get("ratio"), 2)))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--eval", type=Path, default=Path(__file__).resolve().parents[1] / "eval")
    args = ap.parse_args(argv)
    for cat in ("walking", "lifting"):
        runs = [(lab, args.eval / f"pipeline_{cat}{suf}.json") for lab, suf in
                (("phase (default)", ""),
                 ("phase, no lookahead (eighth session)", "_8th_session"),
                 ("phase, fourth session", "_4th_session"),
                 ("phase, offset refinement only", "_offset"),
                 ("31-cycle model, offset refinement only", "_31cycle_offset"),
                 ("phase, DP5, 3D guard", "_dp5"),
                 ("phase, refine 0", "_refine0"), ("best", "_best"),
                 ("first (paper)", "_first"))]
        runs = [(lab, json.loads(p.read_text())) for lab, p in runs if p.exists()]
        if not runs:
            continue
        tabs = [rows(r) for _, r in runs]
        print(f"\n### {cat}\n")
        print("| | " + " | ".join(lab for lab, _ in runs) + " |")
        print("|---|" + "---|" * len(runs))
        for i, (name, _) in enumerate(tabs[0]):
            print(f"| {name} | " + " | ".join(t[i][1] if i < len(t) else "-" for t in tabs) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
