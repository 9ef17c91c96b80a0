"""What each change to Algorithm 1 buys on the MPC-imitation example (run on demand; about 2 hours).

Runs the sequential method with one change switched off at a time and prints, side by side in one run,
the certified area inside [-4, 4] x [-2, 2], alpha^B, the number of SDPs and the wall time.
"""
from __future__ import annotations

import time

from nnsos.analysis.sequential_sdp import FAMILIES
from nnsos.examples import get_example
from nnsos.problem import region_area, run_method

VARIANTS = {
    "default (quartic sparse sigma_q, Lyapunov ellipse in the feasible set, 56 pair products per search, "
    "eq_degree 2, ReLU chords on a box, 0.5 % line searches, 2 workers)": ({}, {}),
    "paper's initial P (P - A^T P A = I)": ({"initial_P": None}, {}),
    "line searches to 0.1 % (rel_tol)": ({"ls_tol": None}, {}),
    "line searches to 0.25 %": ({"ls_tol": 0.0025}, {}),
    "all 561 pair products in every search": ({"pairs_keep": None}, {}),
    "no ReLU chords (bounds_box off)": ({"bounds_box": None}, {}),
    "quadratic sigma_q": ({"sigma_q": "quadratic"}, {}),
    "the paper's full quartic basis [x, x^2]": ({"sigma_q": "quartic"}, {}),
    "no pair products g_i g_j": ({"families": FAMILIES, "bounds_box": None, "eq_degree": 0}, {}),
    "B objective on (grow: least integral of sigma_q)": ({"grow": True}, {}),
}


def main() -> None:
    rows = []
    for label, (seq, solver_opts, *model) in VARIANTS.items():
        prob = get_example("mpc")
        prob.settings = prob.settings.updated(sequential=seq, model=model[0] if model else {})
        t0 = time.perf_counter()
        res = run_method(prob, "sequential", solver_options=solver_opts or None)
        wall = time.perf_counter() - t0
        info = res.extra.get("sequential", {})
        its = info.get("iterations", [])
        rows.append((label, res.verdict, region_area(prob, res), res.region_level, len(its), info.get("sdps"), wall))
        print(f"{label}: {rows[-1][1:]}", flush=True)
    print("\n| variant | verdict | certified area | final alpha | iterations | SDPs | wall s |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        area = f"{r[2]:.3f}" if r[2] is not None else "-"
        alpha = f"{r[3]:.4f}" if r[3] is not None else "-"
        print(f"| {r[0]} | {r[1]} | {area} | {alpha} | {r[4]} | {r[5]} | {r[6]:.1f} |")


if __name__ == "__main__":
    main()
