#!/usr/bin/env bash
# Regenerate the sample bags in bags/ (deterministic: fixed seeds). Needs the package installed.
set -euo pipefail
cd "$(dirname "$0")/.."
sim=${MOBMAN_SIMULATE:-mobman-simulate}
$sim drive config/quarter_car_two_link.yaml -o bags/quarter_car_drive.mcap --theta 0,0.6 --seed 1 --realisations 1000
$sim drive config/half_car_two_link.yaml -o bags/half_car_drive.mcap --theta 0,0.6 --speed 2.5 --seed 2 --realisations 1000
$sim drive config/nonwheeled_two_link.yaml -o bags/ship_deck.mcap --theta 0.3,0.9 --duration 10 --seed 3 --realisations 1000
ls -la bags/*.mcap
