#!/bin/bash
# Trains a Spread-3 and a Walker2d policy briefly, records a video of each with
# rllib evaluate --video, and keeps one frame of each as PNG under docs/media/
# (run from anywhere: bash docs/media/make_frames.sh; OUT= chooses the scratch folder).
set -euo pipefail
cd "$(dirname "$0")/../.." && . .venv/bin/activate
export RAY_ADDRESS=local OMP_NUM_THREADS=1
mkdir -p "${OUT:-/tmp/rllib_mappg_frames}"
rm -rf ${OUT:-/tmp/rllib_mappg_frames}/spread-video ${OUT:-/tmp/rllib_mappg_frames}/walker-video
rllib train file tuned_examples/mappo_spread.yaml --stop-timesteps 500000 --storage-path ${OUT:-/tmp/rllib_mappg_frames} --name spread-video --config '{"seed": 0}' | grep -E "iter +(1|50|100|150) |Final" 
rllib train file tuned_examples/mappg_walker.yaml --stop-timesteps 300000 --storage-path ${OUT:-/tmp/rllib_mappg_frames} --name walker-video --config '{"seed": 0, "md_anneal_timesteps": 300000}' | grep -E "iter +(1|25|50|75) |Final"
S=$(ls -d ${OUT:-/tmp/rllib_mappg_frames}/spread-video/*/checkpoint_* | sort | tail -1)
W=$(ls -d ${OUT:-/tmp/rllib_mappg_frames}/walker-video/*/checkpoint_* | sort | tail -1)
rllib evaluate "$S" --episodes 5 --video ${OUT:-/tmp/rllib_mappg_frames}/spread3.gif --force
rllib evaluate "$W" --episodes 2 --video ${OUT:-/tmp/rllib_mappg_frames}/walker.gif --force
mkdir -p docs/media
python - <<'PY'
import imageio.v3 as iio, numpy as np
s = iio.imread("${OUT:-/tmp/rllib_mappg_frames}/spread3.gif", index=None)
w = iio.imread("${OUT:-/tmp/rllib_mappg_frames}/walker.gif", index=None)
print("spread frames", s.shape, "walker frames", w.shape)
iio.imwrite("docs/media/spread3_trained_frame.png", np.asarray(s[min(len(s) - 1, len(s) // 2)])[..., :3])
iio.imwrite("docs/media/walker2d_frame.png", np.asarray(w[min(len(w) - 1, len(w) // 2)])[..., :3])
PY
ls -la docs/media
