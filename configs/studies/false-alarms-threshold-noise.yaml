# False alarms of the paper's detector over its threshold and the current sensor's noise,
# fault-free: where the raw residual's noise crosses a fixed threshold. 4 x 4 points,
# 5 seeds of 120 s each (10 simulated minutes a point).
#   smofc sweep configs/studies/false-alarms-threshold-noise.yaml --out out/far
name: false-alarms-threshold-noise
base: fault-free
preset: paper
duration_s: 120
axes:
  fdi.threshold_rpm: [4, 6, 8, 10]
  sensors.current_noise_rms_a: {from: 0.0025, to: 0.02, steps: 4, scale: log}   # A: 2.5, 5 (nominal), 10, 20 mA
seeds: 5
metrics: [false_alarms, estimate_rms_rpm]
