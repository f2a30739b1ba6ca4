#!/usr/bin/env bash
# Stage 10 (reproduce): the whole benchmark in one command, `nyud reproduce --preset demo`:
# synthesise `nyud synth --preset demo`'s 12 rooms in the NYU raw-dump format with their
# scene-completion truth, extract and register the labelled frames, fill their depth, import the
# LabelMe polygons and support relations, build synthetic@1.0.0 (with its split sets, the true
# support extents and the completion truth), then fit, predict and score every
# registered baseline with its thesis table's protocol and regenerate tables, plots and page.
# The method families with their own demo stage run there on reduced protocols (see --skip);
# `nyud reproduce --preset benchmark` is the full protocol. The later stages explain the steps.
set -euo pipefail
# --no-page: stage 90 writes the page once the other stages have run. --skip: the method
# families that have their own demo stage (support/structure 50, semantic 52, segmentation 54,
# instances 56, completion, extents and the Figure 8.4 shape benchmark 48, ...) run there, on
# reduced protocols that fit the demo's budget and say so; here runs every other registered
# baseline (none today: a new family without a demo stage of its own runs here).
# `nyud reproduce --preset benchmark` runs them all (and the 80/80 shape benchmark).
SKIP=('support-*' 'structure-*' 'semantic-*' 'proposals-*' 'instance-*' 'region-features-*' 'completion-*'
      'extent-*' 'shapes-benchmark')
set +o pipefail
"$NYUD" --quiet reproduce --preset demo -o "$DEMO" --workers 2 --no-page \
    --skip "${SKIP[@]}" 2>&1 | tee "$DEMO/reproduce.log" \
    | sed -e '/^report: /d' -e '/^wrote /d'
status=${PIPESTATUS[0]}
set -o pipefail
# exit 1 = some baseline jobs failed (each named above); the demo goes on to show the rest
if [ "$status" -eq 1 ]; then
    echo "reproduce: some baseline jobs FAILED (named above, logs in $DEMO/logs); the demo goes on"
elif [ "$status" -ne 0 ]; then
    exit "$status"
fi
{
  echo "reproduce:               $DEMO/reproduce.log (steps, timings: $DEMO/reproduce-summary.json; resumable: $DEMO/reproduce-state.json)"
  echo "synth:                   $DEMO/synth (scenes.json, raw dumps, LabelMe, support, calibration, truth, extents)"
} >> "$DEMO/OUTPUTS.txt"
