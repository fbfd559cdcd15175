"""Telemetry off the real-time path: the loop writes each tick into a shared-memory ring
(:mod:`.ring`), a separate process (:mod:`.streamer`) batches it into Rerun
(:mod:`.rerun_sink`). The lockstep simulator writes the same streams with the same sink."""
