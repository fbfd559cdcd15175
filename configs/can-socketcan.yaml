# The production transport: SocketCAN on vcan0 (or a real can0). Use this can: section
# in place of the localbus one of drive.yaml / default.yaml; nothing else changes.
can:
  interface: socketcan
  channel: vcan0
  receive_own_messages: false
