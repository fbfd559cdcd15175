"""The CAN protocol: the contract between the controller and any drive, simulated or real
(``imdu_template.dbc``, node addressing and the codecs compiled from it). Imports nothing of either side."""

from smofc_common.compiled import attach

attach(__name__, __path__)  # the layouts rendered from the DBC (smofc_protocol.layouts) run compiled
