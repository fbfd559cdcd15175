# Detection delay of the paper's detector over its threshold and the incipient fault's
# slope (the paper's Fig. 13, one curve per threshold): 3 x 5 points, 10 seeds each.
#   smofc sweep configs/studies/delay-threshold-slope.yaml --out out/delay
name: delay-threshold-slope
base: incipient            # Sf at 5 s, U 1 rpm/s (hw/faults.py), ramp to 100 rpm
preset: paper              # absolute threshold on the raw residual, sample by sample
duration_s: 20               # s: the slowest point (Sf 0.3, 12 rpm) detects ~5 s after the fault
axes:
  fdi.threshold_rpm: [6, 8, 12]
  fault.slope: {from: 0.3, to: 1.3, steps: 5}
seeds: 10
metrics: [detection_delay_s, false_alarms, tracking_rms_after_detection_rpm]
