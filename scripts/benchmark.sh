#!/usr/bin/env bash
# Set up the environment (scripts/setup.sh) and run the main job on the CPU.
# Until the experiment suite lands (`autoserl-bench run all`) this is the interventions against
# scripted worst-case policies on the kinematic cell and the two simulated insertion tasks;
# extra arguments go to that command, e.g. `bash scripts/benchmark.sh --plot interventions.png`.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
exec .venv/bin/autoserl-bench interventions --task kinematic_insertion plug_insertion usb_insertion "$@"
