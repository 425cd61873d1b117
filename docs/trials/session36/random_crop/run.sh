#!/bin/bash
# random view, ten scans, min_obs 5, with a crop box 10 cm above the soil; scenes whose random
# view confirmed a fruit on the soil in session 35, plus two controls (7000, 8000)
cd "$(dirname "$0")/../../../.."  # the repository root
for s in 7001 7007 7016 8006 8015 8018 9015 9023 7000 8000; do
  target/release/ff3d trial --trials 1 --seed $s --scans-per-view 10 -p map.min_observations:=5 -p "map.crop_box_m:=[-1.0, -2.0, -0.65, 3.0, 2.0, 2.0]" --planners random --json > docs/trials/session36/random_crop/random_crop_$s.json
done

