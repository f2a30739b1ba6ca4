#!/usr/bin/env bash
# Stage 10 (reproduce): the whole benchmark in one command, `nyud reproduce --preset demo`:
# synthesise 12 rooms in the NYU raw-dump format, extract and register the labelled frames,
# fill their depth, import the LabelMe polygons and support relations, build synthetic@1.0.0
# (with its split sets and the true support extents), then fit, predict and score every
# registered baseline with its thesis table's protocol and regenerate tables, plots and page.
# The demo preset runs a reduced protocol (2 of the 10 random splits of Tables 4.1-4.3) and says
# so; `nyud reproduce --preset benchmark` is the full one. The later stages explain the steps.
set -euo pipefail
# (--no-page: stage 90 writes the page once the other stages have run)
"$NYUD" --quiet reproduce --preset demo -o "$DEMO" --workers 2 --no-page 2>&1 | tee "$DEMO/reproduce.log" \
    | grep -v -e '^report: ' -e '^wrote '
{
  echo "reproduce:               $DEMO/reproduce.log (steps, timings: $DEMO/reproduce-summary.json; resumable: $DEMO/reproduce-state.json)"
  echo "synth:                   $DEMO/synth (scenes.json, raw dumps, LabelMe, support, calibration, truth, extents)"
} >> "$DEMO/OUTPUTS.txt"
