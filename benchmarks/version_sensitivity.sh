#!/usr/bin/env bash
# What a version change does to results: the fingerprints of benchmarks/version_sensitivity.py
# under requirements.lock, then under installs that differ from it in one package each.
#     bash benchmarks/version_sensitivity.sh [WORKDIR]      (needs uv: pip install uv)
# Each install is a uv virtualenv in WORKDIR (default /tmp/antmorph-versions) made from the lock
# from the lock with one package (and its own family) changed; the results are printed and kept in WORKDIR/*.txt.
set -euo pipefail
cd "$(dirname "$0")/.."
work=${1:-/tmp/antmorph-versions}
mkdir -p "$work"
variants=(
    "locked"
    "mujoco==4.0.1"
    "mujoco==3.17.0"
    "numpy==2.3.5"
    "numba==0.67.0"
    "scikit-learn==1.8.0"
)
for variant in "${variants[@]}"; do
    env="$work/${variant//[=.]/_}"
    if [ ! -x "$env/bin/python" ]; then
        # the lock less the changed package's family (mujoco-core, llvmlite, ...), plus the variant
        family=${variant%%==*}
        [ "$family" = numba ] && family="numba|llvmlite"
        [ "$family" = mujoco ] && family="mujoco|dm-control"
        grep -v -E "^($family)(-[a-z-]+)?==" requirements.lock > "$work/lock.txt"
        [ "$variant" = locked ] && variant_req=() || variant_req=("$variant")
        uv venv -q -p python3 "$env"
        uv pip install -q -p "$env/bin/python" -r "$work/lock.txt" "${variant_req[@]}" -e .
    fi
    if [ "$variant" = locked ]; then
        "$env/bin/python" benchmarks/version_sensitivity.py --out "$work/locked.json"
    else
        echo "== $variant"
        "$env/bin/python" benchmarks/version_sensitivity.py --compare "$work/locked.json" \
            | tee "$work/${variant//[=.]/_}.txt"
    fi
done
