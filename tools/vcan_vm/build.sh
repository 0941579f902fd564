#!/usr/bin/env bash
# Builds (or reuses) the vcan test VM's kernel and initramfs under build/vcan-vm/.
# The recipe lives in vm.py beside this script, which the tests call too: one source of truth.
#   tools/vcan_vm/build.sh [--refresh]
set -euo pipefail
exec python3 "$(dirname "$0")/vm.py" build "$@"
