"""The paper's Sec. IV experiments on our plant, in lockstep: ``smofc experiment paper``.

``catalog`` says what runs (scenarios, the paper's numbers), ``runner`` runs it on every
core with a progress bar, ``analysis`` turns summaries into the table, the delay curve
and its fit, ``figures`` draws them (matplotlib), ``report`` writes report.md.
"""
