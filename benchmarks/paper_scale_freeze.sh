#!/bin/sh
# The frozen install of issue 33's runs: antmorph at REVISION, unpacked from git (git archive)
# into DIR/src and installed, not editable, with requirements.lock into DIR/.venv, so that no
# later commit to this checkout changes what the experiment runs. Records the full revision in
# DIR/REVISION.
#
#     sh benchmarks/paper_scale_freeze.sh REVISION DIR
#     DIR/.venv/bin/python DIR/src/benchmarks/paper_scale_run.py --db paper.db
set -eu
revision=$(git -C "$(dirname "$0")/.." rev-parse --verify "$1^{commit}")
dir=$2
mkdir -p "$dir/src"
git -C "$(dirname "$0")/.." archive "$revision" | tar -x -C "$dir/src"
python3 -m venv "$dir/.venv"
"$dir/.venv/bin/pip" install -q -r "$dir/src/requirements.lock" "$dir/src"
echo "$revision" > "$dir/REVISION"
"$dir/.venv/bin/antmorph" --version
