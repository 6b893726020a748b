#!/bin/sh
# Data-parallel training throughput: 1 vs 2 local processes (`codetalker train --nproc`,
# each with 1 thread), stage I of the synthetic config (config/synth/stage1.yaml) and of
# the full VOCASET config (config/vocaset/stage1.yaml: 5023 vertices, hidden 1024) on random
# data in the VOCASET layout (written here; 120 frames per sequence).
#   scripts/bench_ddp.sh [BUILD_DIR] [WORK_DIR] [STEPS]
# Prints steps/s (optimizer steps of one sample per rank), samples/s, the scaling efficiency
# (samples/s with N processes / (N x samples/s with 1)) and the share of rank 0's time spent
# all-reducing gradients (what overlapping communication with backward could save at most).
set -eu
BUILD=${1:-build}
WORK=${2:-bench-ddp}
STEPS=${3:-40}
CLI=$BUILD/codetalker
PY=/usr/bin/python3
mkdir -p "$WORK"

# A random dataset: 8 subjects x 4 sentences, templates + (120, V*3) vertex sequences.
make_data() {  # DIR VERTS
  [ -f "$1/templates.pkl" ] && return 0
  $PY - "$1" "$2" <<'PYEOF'
import os, pickle, sys, wave
import numpy as np
root, verts = sys.argv[1], int(sys.argv[2])
os.makedirs(root + "/wav", exist_ok=True)
os.makedirs(root + "/vertices_npy", exist_ok=True)
rng = np.random.default_rng(0)
templates = {}
for s in range(8):
    subj = "BenchFace_%02d_TA" % s
    t = (rng.standard_normal((verts, 3)) * 0.05).astype(np.float32)
    templates[subj] = t
    for k in range(1, 5):
        stem = "%s_sentence%02d" % (subj, k)
        with wave.open(root + "/wav/" + stem + ".wav", "wb") as w:
            w.setnchannels(1); w.setsampwidth(2); w.setframerate(16000); w.writeframes(b"\0\0" * 1600)
        seq = t.reshape(1, -1) + 0.01 * rng.standard_normal((120, verts * 3)).astype(np.float32)
        np.save(root + "/vertices_npy/" + stem + ".npy", seq.astype(np.float32))
with open(root + "/templates.pkl", "wb") as f:
    pickle.dump(templates, f, protocol=2)
PYEOF
}

SUBJECTS="BenchFace_00_TA BenchFace_01_TA BenchFace_02_TA BenchFace_03_TA BenchFace_04_TA BenchFace_05_TA BenchFace_06_TA BenchFace_07_TA"

# steps/s between the 3rd and the last logged step, and the gradient all-reduce share.
rate() {  # LOGDIR NPROC
  $PY - "$1" "$2" <<'PYEOF'
import json, sys
lines = [json.loads(l) for l in open(sys.argv[1] + "/train_log.jsonl")]
steps = [l for l in lines if l["kind"] == "step"]
a, b = steps[2], steps[-1]
dt = b["time"] - a["time"]
sps = (b["step"] - a["step"]) / dt
sync = [l.get("grad_sync_s") for l in lines if l["kind"] == "epoch" and "grad_sync_s" in l]
wall = steps[-1]["time"] - steps[0]["time"]
share = "%.0f%%" % (100 * sync[-1] / wall) if sync and wall > 0 else "-"
print("%.3f %s" % (sps, share))
PYEOF
}

printf '%-28s %5s %9s %10s %11s %12s\n' config procs steps/s samples/s efficiency allreduce
for spec in "synth:config/synth/stage1.yaml:1536" "vocaset:config/vocaset/stage1.yaml:5023"; do
  name=${spec%%:*}; rest=${spec#*:}; cfg=${rest%%:*}; verts=${rest#*:}
  data="$WORK/data-$name"
  make_data "$data" "$verts"
  base=""
  for n in 1 2; do
    out="$WORK/run-$name-$n"
    rm -rf "$out"
    nice -n 10 "$CLI" --threads 1 -q train --config "$cfg" --nproc "$n" \
      data_root "$data" train_subjects "'$SUBJECTS'" val_subjects BenchFace_07_TA test_subjects BenchFace_07_TA \
      save_path "$out" epochs 100000 max_steps "$STEPS" print_freq 1 evaluate False save_freq 100000 \
      > "$out.log" 2>&1 || { cat "$out.log"; exit 1; }
    set -- $(rate "$out" "$n")
    sps=$1; share=$2
    samples=$($PY -c "print('%.3f' % ($sps * $n))")
    [ -z "$base" ] && base=$samples
    eff=$($PY -c "print('%.0f%%' % (100 * $samples / ($n * $base)))")
    printf '%-28s %5s %9s %10s %11s %12s\n' "$cfg" "$n" "$sps" "$samples" "$eff" "$share"
  done
done
