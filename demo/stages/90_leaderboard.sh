# Leaderboard: regenerate the thesis's tables, the plots and the static page from every result
# the demo scored (recorded by `nyud score --record --db $DEMO/leaderboard.sqlite` in stage 50).
DB="$DEMO/leaderboard.sqlite"
OUT="$DEMO/leaderboard"
if [ ! -f "$DB" ]; then
    echo "leaderboard: no results were recorded in $DB (no scoring stage ran); nothing to show"
    echo "leaderboard:             skipped, no results recorded in $DB" >> "$DEMO/OUTPUTS.txt"
    exit 0
fi
mkdir -p "$OUT"
"$NYUD" --quiet leaderboard list --db "$DB"
"$NYUD" --quiet leaderboard tables --db "$DB" -o "$OUT/tables" > "$OUT/tables.log"
sed -n 's/^note: /tables: /p' "$OUT/tables.log"
"$NYUD" --quiet leaderboard plots --db "$DB" -o "$OUT/plots" > "$OUT/plots.log"
# one summary line: plots whose methods have no results yet are not drawn (reasons in the log)
skipped=$(grep -c '^skipped ' "$OUT/plots.log" || true)
if [ "$skipped" -gt 0 ]; then
    echo "plots not drawn (no data yet): $skipped; why, plot by plot: $OUT/plots.log"
fi
INDEX="$("$NYUD" --quiet leaderboard html --db "$DB" -o "$OUT" ${SUBMISSIONS:+--submissions "$SUBMISSIONS"})"
echo "leaderboard index page: $INDEX"
echo "leaderboard tables:      $OUT/tables/README.md (Markdown, LaTeX, CSV)" >> "$DEMO/OUTPUTS.txt"
echo "leaderboard plots:       $OUT/plots (PNG, SVG)" >> "$DEMO/OUTPUTS.txt"
echo "leaderboard page:        $INDEX" >> "$DEMO/OUTPUTS.txt"
