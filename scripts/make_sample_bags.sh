#!/usr/bin/env bash
# Regenerate the sample bags in bags/ (deterministic: fixed seeds). Needs the package installed.
set -euo pipefail
cd "$(dirname "$0")/.."
sim=${MOBMAN_SIMULATE:-mobman-simulate}
$sim drive config/quarter_car_two_link.yaml -o bags/quarter_car_drive.mcap --theta 0,0.6 --seed 1 --realisations 1000
$sim drive config/half_car_two_link.yaml -o bags/half_car_drive.mcap --theta 0,0.6 --moving-speed 2.5 --seed 2 --realisations 1000
$sim drive config/nonwheeled_two_link.yaml -o bags/ship_deck.mcap --theta 0.3,0.9 --duration 10 --seed 3 --realisations 1000
# identification campaign on the thesis arm ("actual" values of table 10.1), poses of table 10.2 case 1
$sim campaign config/thesis_arm_actual.yaml -o bags/thesis_campaign.mcap --degrees \
    --poses "0,0;10,45.5;0,85.6;45,135;115,180" --frequencies 1.6,5.5,12.7 --dwell 6 --rate 100 --seed 4
ls -la bags/thesis_campaign.mcap
# identification campaign on a UR5e bolted to a shaker ("actual" joints of config/ur5e_shaker_actual.yaml): four poses,
# two frequencies, three axes, 8 s each, the shaker switched on abruptly; motion capture 30 um and 50 urad
$sim campaign config/ur5e_shaker_actual.yaml -o bags/ur5e_campaign.mcap \
    --poses "0,-1.2,1.6,-1.9,-1.57,0;0.5,-0.6,1.0,-1.0,1.0,0.5;1.0,-2.0,2.2,0.3,-0.8,1.2;-0.8,-1.0,-1.4,-2.2,1.2,-0.6" \
    --frequencies 6,17 --axes x,y,z --dwell 8 --rate 100 --tip-noise 3e-5 --tip-angle-noise 5e-5 --seed 5
ls -la bags/ur5e_campaign.mcap
