#!/bin/bash
# The whole pipeline from a fresh clone, timed: the README's main command on a params profile.
#   bash benchmarks/fresh_clone.sh [profile|default] [/tmp/rlt_<profile>] [jobs]
# Clones HEAD (no DVC cache, no outputs), overlays profiles/<profile>.yaml on params.yaml there
# ("default": params.yaml as committed) and runs `python -m rlt.repro -j <jobs>`; prints the wall
# time. PYTHONPATH makes every stage import the clone's own `rlt`, not the editable install's
# checkout, so editing the original checkout meanwhile cannot change the run.
set -euo pipefail
SRC=$(cd "$(dirname "$0")/.." && pwd)
PROFILE=${1:-smoke}
DST=${2:-/tmp/rlt_$PROFILE}
JOBS=${3:-2}
rm -rf "$DST"
git clone -q "$SRC" "$DST"
cd "$DST"
export PYTHONPATH="$DST${PYTHONPATH:+:$PYTHONPATH}"
if [ "$PROFILE" != default ]; then
  PROFILE=$PROFILE python - <<'PY'
import os, yaml
from rlt.profiles import load_profile, merged
p = yaml.safe_load(open("params.yaml"))
yaml.safe_dump(merged(load_profile(os.environ["PROFILE"]), p), open("params.yaml", "w"), sort_keys=False)
PY
fi
python -c "import rlt, sys; sys.exit(0 if rlt.__file__.startswith('$DST') else 'rlt imports from ' + rlt.__file__)"
# The CPU decides the float32 rounding, hence the bits (docs/reproducibility.md): say which one.
echo "host: $(lscpu | sed -n 's/^Model name: *//p' | head -1), $(nproc) cores; torch kernels: $(python -c 'import torch; print(torch.backends.cpu.get_cpu_capability())')"
start=$(date +%s)
python -m rlt.repro -j "$JOBS"
echo "fresh-clone $PROFILE pipeline: $(( $(date +%s) - start )) s wall"
ls reports/figures reports/README.md
