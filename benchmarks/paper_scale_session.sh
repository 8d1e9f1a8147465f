#!/bin/sh
# Issue 33's runs from one session to the next: what each session does at its start and before
# it stops, in one place, so that no step is forgotten over the ~15 sessions the runs take.
#
#     sh benchmarks/paper_scale_session.sh start [DIR]   # at a session's start
#     sh benchmarks/paper_scale_session.sh status [DIR]  # the runs, their pace and ETA
#     sh benchmarks/paper_scale_session.sh stop [DIR]    # before the session ends
#
# DIR (default /root/antmorph-paper) holds the experiment: frozen/ (the frozen install of
# REVISION, below), paper.db, run.out (the driver's log, appended to), backups/ and out/.
#
# start: says whether DIR survived (a machine that kept it) or not (a new machine: it makes the
#   frozen install again from this checkout's git history and the database starts from
#   nothing); then starts the driver (benchmarks/paper_scale_run.py of the frozen install)
#   unless it runs already. The driver resumes every run where it stopped.
# stop: a checked `antmorph db backup` into DIR/backups (the last three are kept) and the
#   rerun's check against the lost runs' published numbers (docs/paper-scale/rerun.json); the
#   driver goes on until the machine stops it.
#
# Needs the checkout's .venv (README's set-up) for the status and the checks.
set -eu
REVISION=84c9d58  # the frozen install of the whole experiment (docs/paper-scale.md)
here=$(cd "$(dirname "$0")/.." && pwd)
dir=${2:-/root/antmorph-paper}
antmorph="$here/.venv/bin/antmorph"
driver() { pgrep -f "frozen/src/benchmarks/paper_scale_run.py" | tr '\n' ' ' || true; }

case "${1:-}" in
start)
    if [ -x "$dir/frozen/.venv/bin/python" ]; then
        echo "$dir survived: $(cat "$dir/frozen/REVISION"), $(ls "$dir/backups" 2>/dev/null | wc -l) backups"
    else
        echo "$dir is missing: a new machine; making the frozen install of $REVISION again"
        mkdir -p "$dir"
        sh "$here/benchmarks/paper_scale_freeze.sh" "$REVISION" "$dir/frozen"
    fi
    if [ -n "$(driver)" ]; then
        echo "the driver runs already (pid $(driver))"
    else
        cd "$dir"
        setsid nohup frozen/.venv/bin/python frozen/src/benchmarks/paper_scale_run.py \
            --db paper.db >> run.out 2>&1 < /dev/null &
        sleep 5
        echo "driver started (pid $(driver)); its log: $dir/run.out"
    fi
    ;;
status)
    echo "driver: $(driver)"
    [ -f "$dir/paper.db" ] && nice -n 19 "$antmorph" runs --db "$dir/paper.db"
    tail -n 2 "$(ls -t "$dir"/run.out* | head -n 1)"  # the log written last
    ;;
stop)
    mkdir -p "$dir/backups" "$dir/out"
    nice -n 19 "$antmorph" db backup "$dir/backups/paper-$(date -u +%Y%m%dT%H%M).db" --db "$dir/paper.db"
    ls -1t "$dir"/backups/paper-*.db | tail -n +4 | xargs -r rm --
    cd "$here/benchmarks"
    nice -n 19 ../.venv/bin/python paper_scale_rerun.py --db "$dir/paper.db" \
        --published ../docs/paper-scale --scored "$dir/out/checkpoints.json" \
        --out ../docs/paper-scale/rerun.json
    ;;
*)
    echo "usage: sh benchmarks/paper_scale_session.sh start|status|stop [DIR]" >&2
    exit 2
    ;;
esac
