# Leaderboard: regenerate the thesis's tables, the plots and the static page from every result
# the demo scored (recorded by `nyud score --record --db $DEMO/leaderboard.sqlite` in stage 10).
DB="$DEMO/leaderboard.sqlite"
OUT="$DEMO/leaderboard"
if [ ! -f "$DB" ]; then
    echo "leaderboard: no results were recorded in $DB (no scoring stage ran); nothing to show"
    echo "leaderboard:             skipped, no results recorded in $DB" >> "$DEMO/OUTPUTS.txt"
    exit 0
fi
mkdir -p "$OUT"
# the list of every result, beside the page (it reads the store only, on the core the page's
# serial parts leave idle)
"$NYUD" --quiet leaderboard list --db "$DB" > "$OUT/results.txt" & list=$!
# the page writes the tables (Markdown, LaTeX, CSV: $OUT/tables, with their notes) and the plots
# too ($OUT/plots); one summary line for the plots without data
SUBS=()
[ -d "$DEMO/submissions" ] && SUBS=(--submissions "$DEMO/submissions")   # for the method drawings
# Figure 8.4's shape benchmark (stage 48, reduced protocol) is a report, not a recorded result
FIG84="$DEMO/results/figure-8.4/figure-8.4.json"
[ -f "$FIG84" ] && SUBS+=(--figure-8.4 "$FIG84")
# the real NYU V2 sample frame through chapter 8's pipeline (when the shared anchors are here)
REAL="$PWD/../shared/anchors/nyu/rcnn-depth-demo-data"
[ -f "$REAL/depth.png" ] && SUBS+=(--real-frame "$REAL")
# --workers 2: the method drawings (most of the time) are drawn two at a time, same files
INDEX="$("$NYUD" --quiet leaderboard html --db "$DB" -o "$OUT" --workers 2 "${SUBS[@]}")"
wait "$list"
echo "   $(( $(wc -l < "$OUT/results.txt") - 2 )) recorded results (list, in per cent: $OUT/results.txt)"
sed 's/^/tables: /' "$OUT/tables/notes.txt"
skipped=$(grep -c '^skipped ' "$OUT/plots/skipped.txt" || true)
if [ "$skipped" -gt 0 ]; then
    echo "plots not drawn (no data yet): $skipped; why, plot by plot: $OUT/plots/skipped.txt"
fi
# a drawer that raised is a bug, never "no data": said apart, with its first reason
failed=$(grep -c '^failed ' "$OUT/plots/skipped.txt" || true)
if [ "$failed" -gt 0 ]; then
    echo "drawings FAILED (a drawer raised, a bug): $failed; e.g. $(grep -m1 '^failed ' "$OUT/plots/skipped.txt" | cut -c1-200)"
fi
echo "leaderboard index page: $INDEX"
echo "leaderboard tables:      $OUT/tables/README.md (Markdown, LaTeX, CSV)" >> "$DEMO/OUTPUTS.txt"
echo "leaderboard plots:       $OUT/plots (PNG, SVG)" >> "$DEMO/OUTPUTS.txt"
echo "leaderboard page:        $INDEX" >> "$DEMO/OUTPUTS.txt"
