# The paper's configuration (Sec. III-IV): fixed model, absolute 8 rpm threshold followed
# sample by sample. Everything else as configs/default.yaml (the built-in defaults).
#   smofc run --config configs/paper.yaml      (or: smofc run --preset paper)
core:
  preset: paper
