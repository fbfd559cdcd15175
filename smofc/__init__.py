"""The outer layer: the ``smofc`` command dispatcher, the lockstep simulator and the paper's
experiments, composing the drive side (``hw``) and the controller (``smofc_daemon``)."""
