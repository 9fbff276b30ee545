#!/usr/bin/env bash
# Two "hosts" on this machine: network namespaces A (master_controller + master_device_sim + channel) and
# B (slave), linked by a veth, or by the user-space delay relay when --delay is given; optional nftables
# loss. Runs `lff-bringup --only master,channel` in A and `--only slave` in B, prints both summaries and
# the link statistics, deletes everything at the end (also on Ctrl-C). Needs root, iproute2, nftables.
#
#   scripts/multihost_demo.sh                                   # plain veth
#   scripts/multihost_demo.sh --delay 0.015 --jitter 0.003 --loss 0.01
#   scripts/multihost_demo.sh --delay 0.015 -- --duration 10 --set channel.forward.delay_s=0.0
#
# Everything after `--` goes to lff-bringup on both sides. See docs/multihost.md.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
[[ $(id -u) -eq 0 ]] || { echo "multihost_demo: needs root (ip netns)" >&2; exit 2; }
command -v nft >/dev/null || { echo "multihost_demo: nft not found: apt-get install nftables" >&2; exit 2; }
exec "$ROOT/scripts/venv_exec.sh" python -m lff_bringup.net.netns split "$@"
