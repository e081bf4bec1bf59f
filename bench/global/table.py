"""Print the Markdown table of bench/global/reference.json (problem, best, default, gap).

    python bench/global/table.py [reference.json]
"""

import json
import sys
from pathlib import Path

path = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(__file__).resolve().parent / "reference.json"
reference = json.loads(path.read_text())
print("| problem | duration | best cost | best class (a, b) | best T [s] | default cost | default class | gap | best known | converged on the mesh | accurate of refined | distinct accurate optima | brute-force wall [s] |")
print("|---|---|---:|---|---:|---:|---|---:|---:|---:|---:|---:|---:|")
for name, r in reference["problems"].items():
    d = r["default"]
    gap = "n/a" if r["default_gap"] is None else f"{100 * r['default_gap']:.2f}%"
    bk = "n/a" if r.get("best_known_cost") is None else f"{r['best_known_cost']:.4f}" + (" (default)" if r.get("best_known_source") == "default" else "")
    default = "failed" if d["cost"] is None else f"{d['cost']:.4f}"
    print(
        f"| {name} | {'free' if r['free_duration'] else 'fixed'} | {r['best_cost']:.4f} | ({r['best_class'][0]:+d}, {r['best_class'][1]:+d}) "
        f"| {r['best_duration']:.3f} | {default} | ({d['class'][0]:+d}, {d['class'][1]:+d}) | {gap} | {bk} "
        f"| {r.get('converged_on_mesh', r['converged'])}/{r['starts']} | {r['converged']}/{r.get('refined', r['starts'])} "
        f"| {r['distinct_optima']} | {r['brute_force_wall_s']:.0f} |"
    )
total = reference.get("total_wall_s")
if total is not None:
    print(f"\nTotal wall time {total / 60:.1f} min for {sum(r['starts'] for r in reference['problems'].values())} starts.")
