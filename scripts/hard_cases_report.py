"""Run the hard-case suite (models/hard_cases.toml) on both backends and print what each
check measured, as a Markdown table (the numbers quoted in docs/hard_cases.md).

    python scripts/hard_cases_report.py [--case NAME ...] [--backend bullet]
        [--json out.json] [--long]

``--long`` also runs cases whose Bullet run is disabled for the test suite because of its cost
(with the reference's run length); their reason is printed otherwise.
"""
from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

from bullet_salt.io import dumps
from bullet_salt import backends as registry
from bullet_salt.studies.cases import CASES_FILE, check_refusal, evaluate, load_cases, run_case


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", default=str(CASES_FILE), help="hard-case TOML file")
    ap.add_argument("--case", action="append", help="run only these cases (repeatable)")
    ap.add_argument("--backend", choices=registry.names(), action="append", help="only this backend")
    ap.add_argument("--long", action="store_true", help="also run disabled Bullet cases")
    ap.add_argument("--json", help="write all results to this JSON file")
    args = ap.parse_args(argv)
    cases = load_cases(args.cases)
    names = args.case or list(cases)
    backends = args.backend or list(registry.names())
    results = []
    print("| case | backend | check | measured | limit | unit | ok | detail |")
    print("|---|---|---|---|---|---|---|---|")
    for name in names:
        case = cases[name]
        for b in backends:
            if b not in case.plans:
                continue
            plan = case.plans[b]
            if not plan.enabled:
                # "runs this scene": covered by another case (stiff_drag_*), not disabled for cost
                if not args.long or "runs this scene" in plan.reason or "reference" not in case.plans:
                    print(f"| {name} | {b} | (not run) | | | | | {plan.reason} |")
                    continue
                ref = case.plans["reference"]
                plan = dataclasses.replace(plan, enabled=True, n_bounces=ref.n_bounces, t_end=ref.t_end,
                                           skip=ref.skip, tol=ref.tol, max_wall_s=1e5)
                case = dataclasses.replace(case, plans={**case.plans, b: plan})
            run = run_case(case, b)
            if plan.expect_refusal:
                problems = check_refusal(run)
                results.append({"case": name, "backend": b, "check": "refused", "ok": not problems,
                                "detail": run.refusal or "; ".join(problems), "wall_s": run.wall_s})
                print(f"| {name} | {b} | refused | | | | {'yes' if not problems else '**NO**'} | "
                      f"{run.refusal or '; '.join(problems)} |")
                continue
            for r in evaluate(run):
                results.append(dataclasses.asdict(r) | {"wall_s": run.wall_s})
                print(f"| {name} | {b} | {r.check} | {r.measured:.3g} | {r.limit:.3g} | {r.unit} | "
                      f"{'yes' if r.ok else '**NO**'} | {r.detail} |")
            sys.stdout.flush()
    if args.json:
        Path(args.json).write_text(dumps(results, indent=1))
    return 0 if all(r["ok"] for r in results) else 1


if __name__ == "__main__":
    sys.exit(main())
