#!/usr/bin/env bash
# Runs one shell command in a fresh vcan test VM (or natively with --mode native|auto),
# from the current folder, and exits with its exit code. The repository is on the
# command's PYTHONPATH, so that `python3 -m tests.vcan.smoke_checks kernel` works from anywhere.
#   tools/vcan_vm/run.sh [--timeout S] [--mode vm|native|auto] -- 'python3 -c "import can"'
set -euo pipefail
here="$(cd "$(dirname "$0")/../.." && pwd)"
exec env PYTHONPATH="$here${PYTHONPATH:+:$PYTHONPATH}" python3 "$here/tools/vcan_vm/vm.py" run "$@"
