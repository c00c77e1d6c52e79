#!/usr/bin/env bash
# dbhl's CUDA checks and GPU benchmark on one NVIDIA GPU (sized for an H100: inside 8 minutes,
# Warp's kernel compilation included). Needs a Python with a CUDA build of torch and the gpu extra:
#   pip install -e '.[gpu]'        (mujoco-warp, warp-lang; PYTHON=... to pick the interpreter)
# Prints a table last; OUT=dir also gets gpu_bench.json.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
"$PY" - <<'PYEOF' || exit 2
import importlib.util, sys
missing = [m for m in ("torch", "mujoco", "warp", "mujoco_warp", "rsl_rl") if importlib.util.find_spec(m) is None]
if missing:
    sys.exit(f"gpu bench: error: missing {', '.join(missing)}: pip install -e '.[gpu]' (and a CUDA torch)")
PYEOF
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader || true
export PYTHONPATH=${PYTHONPATH:-}:$(pwd) PYTHONUNBUFFERED=1
# the CUDA checks first (graph replay = plain launches; one-step parity with mujoco.batch on
# CUDA); they also compile the kernels the benchmark uses. Their result does not stop it.
timeout 120 "$PY" -m pytest -q -p no:cacheprovider tests/test_sim_warp.py -k cuda \
  || echo "gpu bench: the CUDA checks did not pass (above)"
exec timeout 350 "$PY" -m dbhl.bench.gpu --json "${OUT:-.}/gpu_bench.json" "$@"
