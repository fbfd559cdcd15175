# The robust default on a motor whose winding resistance is not the model's: the incipient
# fault's detection delay and the healthy estimate's error over the true R / model R
# (one axis, 8 seeds a point).
#   smofc sweep configs/studies/robust-resistance-error.yaml --out out/r-error
name: robust-resistance-error
base: incipient
duration_s: 20
axes:
  plant.r_scale: {from: 0.8, to: 1.3, steps: 6}
seeds: 8
metrics: [detection_delay_s, false_alarms, estimate_rms_rpm]
