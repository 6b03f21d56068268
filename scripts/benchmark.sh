#!/usr/bin/env bash
# Set up the environment (scripts/setup.sh) and run the main job on the CPU.
# Until the simulated tasks land this is the interventions on the kinematic stand-in cell;
# extra arguments go to that command, e.g. `bash scripts/benchmark.sh --plot interventions.png`.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
exec .venv/bin/autoserl-bench interventions "$@"
