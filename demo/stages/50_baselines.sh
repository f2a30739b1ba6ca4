#!/usr/bin/env bash
# Stage 50 (baselines): `nyud reproduce` (stage 10) trained every registered baseline on its
# table's split sets, ran it on the test part and scored it (`nyud score --record`). Here: thesis
# Tables 7.3 and 7.4 on synthetic@1.0.0 with ground-truth regions, ours beside the numbers
# reported in the thesis (NYU Depth V2, not comparable with synthetic rooms).
set -euo pipefail
TABLES="$DEMO/leaderboard/tables/synthetic@1.0.0"
for table in 7.3 7.4; do
    if [ -f "$TABLES/table-$table.md" ]; then
        sed -e '/^- Note: No results yet/d' "$TABLES/table-$table.md"
        echo
    fi
done
failed=$("$PY" -c 'import json, sys; print(len(json.load(open(sys.argv[1])).get("failed", [])))' "$DEMO/reproduce-summary.json")
echo "   baseline jobs: $(ls "$DEMO/results"/*.json 2>/dev/null | grep -vc diagnostics) results in $DEMO/results, $failed failed (see $DEMO/reproduce.log)"
{
  echo "baselines: $TABLES/tables.md (every thesis table on synthetic@1.0.0, with the thesis's numbers beside)"
  echo "baselines: $DEMO/results/<method>[@<split set>].json (nyud score results, recorded in $DEMO/leaderboard.sqlite)"
  echo "baselines: $DEMO/models/<method>.zip (trained model artifacts), $DEMO/submissions/<method> (submissions)"
} >> "$DEMO/OUTPUTS.txt"
