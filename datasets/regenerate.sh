#!/usr/bin/env bash
# Regenerates the sample recordings of datasets/ (see datasets/README.md). Deterministic: the same
# seed gives the same recordings. Needs the set-up of ./dev.sh (run ./dev.sh setup first).
set -euo pipefail
cd "$(dirname "$0")/.."
UAM=.venv/bin/uamtool
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT

# grasp (Section VI), stack 4, rendered camera: MCAP as uamtool simulate writes it
$UAM -q simulate --scenario grasp --stack 4 --seed 0 --out "$tmp/grasp"
rm -rf datasets/grasp-stack4 && mkdir -p datasets/grasp-stack4
cp "$tmp/grasp/recording.mcap" "$tmp/grasp/topics.toml" datasets/grasp-stack4/

# plug (Section VII), stack 4, rendered camera: converted to a ROS 1 .bag with bz2 chunks
$UAM -q simulate --scenario plug --stack 4 --seed 0 --out "$tmp/plug"
rm -rf datasets/plug-stack4 && mkdir -p datasets/plug-stack4
.venv/bin/python -c "import sys; from uamtool.io.logs.convert import convert_log; convert_log(sys.argv[1], sys.argv[2], 'ros1', compression='bz2')" \
  "$tmp/plug/recording.mcap" datasets/plug-stack4/recording.bag
cp "$tmp/plug/topics.toml" datasets/plug-stack4/
du -sh datasets/*/
