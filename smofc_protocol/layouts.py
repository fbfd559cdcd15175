"""The encode and decode of every message of the DBC without multiplexing: rendered from
smofc_protocol/imdu_template.dbc by smofc_protocol.frame_layout (``python scripts/gen_docs.py``);
do not edit. It is compiled with the core; ``Codec`` takes a message's pair from here only
when DIGESTS holds the sha256 of the source the DBC gives for it now."""

import struct
from math import isfinite
from typing import Any, Final

_F32: Final = struct.Struct("<f")
_F64: Final = struct.Struct("<d")


_CHOICES_CTRL_COMMAND_0: Final = frozenset({1, 2})
_CHOICES_CTRL_COMMAND_1: Final = frozenset({0, 1, 2})


def encode_CTRL_COMMAND(command: float, target: float) -> bytes:
    x = 0
    if not isfinite(command):
        raise ValueError('CTRL_COMMAND.command: ' + repr(command) + ' is not finite')
    if command < 1.0:
        command = 1.0
    if command > 2.0:
        command = 2.0
    r_command: int = round(command)
    x |= (r_command & 0xff) << 0
    if not isfinite(target):
        raise ValueError('CTRL_COMMAND.target: ' + repr(target) + ' is not finite')
    if target < 0.0:
        target = 0.0
    if target > 2.0:
        target = 2.0
    r_target: int = round(target)
    x |= (r_target & 0xff) << 8
    return x.to_bytes(2, 'little')


def decode_CTRL_COMMAND(data: bytes) -> dict[str, Any] | str:
    if len(data) != 2:
        return 'bad_length'
    x = int.from_bytes(data, 'little')
    r0 = (x >> 0) & 0xff
    r1 = (x >> 8) & 0xff
    if r0 not in _CHOICES_CTRL_COMMAND_0:
        return 'unknown_kind'
    if r1 not in _CHOICES_CTRL_COMMAND_1:
        return 'unknown_kind'
    if r0 < 0.999999998999:
        return 'bad_value'
    if r0 > 2.0000000020010003:
        return 'bad_value'
    if r1 > 2.0000000020010003:
        return 'bad_value'
    return {'command': r0, 'target': r1}


def encode_CTRL_DIAG(bad_length: float, bad_value: float, stale_frames: float, refused: float) -> bytes:
    x = 0
    if not isfinite(bad_length):
        raise ValueError('CTRL_DIAG.bad_length: ' + repr(bad_length) + ' is not finite')
    if bad_length < 0.0:
        bad_length = 0.0
    if bad_length > 65535.0:
        bad_length = 65535.0
    r_bad_length: int = round(bad_length)
    x |= (r_bad_length & 0xffff) << 0
    if not isfinite(bad_value):
        raise ValueError('CTRL_DIAG.bad_value: ' + repr(bad_value) + ' is not finite')
    if bad_value < 0.0:
        bad_value = 0.0
    if bad_value > 65535.0:
        bad_value = 65535.0
    r_bad_value: int = round(bad_value)
    x |= (r_bad_value & 0xffff) << 16
    if not isfinite(stale_frames):
        raise ValueError('CTRL_DIAG.stale_frames: ' + repr(stale_frames) + ' is not finite')
    if stale_frames < 0.0:
        stale_frames = 0.0
    if stale_frames > 65535.0:
        stale_frames = 65535.0
    r_stale_frames: int = round(stale_frames)
    x |= (r_stale_frames & 0xffff) << 32
    if not isfinite(refused):
        raise ValueError('CTRL_DIAG.refused: ' + repr(refused) + ' is not finite')
    if refused < 0.0:
        refused = 0.0
    if refused > 65535.0:
        refused = 65535.0
    r_refused: int = round(refused)
    x |= (r_refused & 0xffff) << 48
    return x.to_bytes(8, 'little')


def decode_CTRL_DIAG(data: bytes) -> dict[str, Any] | str:
    if len(data) != 8:
        return 'bad_length'
    x = int.from_bytes(data, 'little')
    r0 = (x >> 0) & 0xffff
    r1 = (x >> 16) & 0xffff
    r2 = (x >> 32) & 0xffff
    r3 = (x >> 48) & 0xffff
    return {'bad_length': r0, 'bad_value': r1, 'stale_frames': r2, 'refused': r3}


_CHOICES_CTRL_HEARTBEAT_0: Final = frozenset({0, 1, 2, 3})
_CHOICES_CTRL_HEARTBEAT_1: Final = frozenset({0, 1, 2})
_CHOICES_CTRL_HEARTBEAT_4: Final = frozenset({0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10})


def encode_CTRL_HEARTBEAT(
    state: float,
    mode: float,
    overruns: float,
    missed_samples: float,
    reason: float,
    node: float,
    latched: float,
    protocol: float,
) -> bytes:
    x = 0
    if not isfinite(state):
        raise ValueError('CTRL_HEARTBEAT.state: ' + repr(state) + ' is not finite')
    if state < 0.0:
        state = 0.0
    if state > 3.0:
        state = 3.0
    r_state: int = round(state)
    x |= (r_state & 0xf) << 0
    if not isfinite(mode):
        raise ValueError('CTRL_HEARTBEAT.mode: ' + repr(mode) + ' is not finite')
    if mode < 0.0:
        mode = 0.0
    if mode > 2.0:
        mode = 2.0
    r_mode: int = round(mode)
    x |= (r_mode & 0xf) << 4
    if not isfinite(overruns):
        raise ValueError('CTRL_HEARTBEAT.overruns: ' + repr(overruns) + ' is not finite')
    if overruns < 0.0:
        overruns = 0.0
    if overruns > 65535.0:
        overruns = 65535.0
    r_overruns: int = round(overruns)
    x |= (r_overruns & 0xffff) << 8
    if not isfinite(missed_samples):
        raise ValueError('CTRL_HEARTBEAT.missed_samples: ' + repr(missed_samples) + ' is not finite')
    if missed_samples < 0.0:
        missed_samples = 0.0
    if missed_samples > 65535.0:
        missed_samples = 65535.0
    r_missed_samples: int = round(missed_samples)
    x |= (r_missed_samples & 0xffff) << 24
    if not isfinite(reason):
        raise ValueError('CTRL_HEARTBEAT.reason: ' + repr(reason) + ' is not finite')
    if reason < 0.0:
        reason = 0.0
    if reason > 10.0:
        reason = 10.0
    r_reason: int = round(reason)
    x |= (r_reason & 0xff) << 40
    if not isfinite(node):
        raise ValueError('CTRL_HEARTBEAT.node: ' + repr(node) + ' is not finite')
    if node < 0.0:
        node = 0.0
    if node > 31.0:
        node = 31.0
    r_node: int = round(node)
    x |= (r_node & 0xff) << 48
    if not isfinite(latched):
        raise ValueError('CTRL_HEARTBEAT.latched: ' + repr(latched) + ' is not finite')
    if latched < 0.0:
        latched = 0.0
    if latched > 1.0:
        latched = 1.0
    r_latched: int = round(latched)
    x |= (r_latched & 0x1) << 56
    if not isfinite(protocol):
        raise ValueError('CTRL_HEARTBEAT.protocol: ' + repr(protocol) + ' is not finite')
    if protocol < 0.0:
        protocol = 0.0
    if protocol > 15.0:
        protocol = 15.0
    r_protocol: int = round(protocol)
    x |= (r_protocol & 0xf) << 60
    return x.to_bytes(8, 'little')


def decode_CTRL_HEARTBEAT(data: bytes) -> dict[str, Any] | str:
    if len(data) != 8:
        return 'bad_length'
    x = int.from_bytes(data, 'little')
    r0 = (x >> 0) & 0xf
    r1 = (x >> 4) & 0xf
    r2 = (x >> 8) & 0xffff
    r3 = (x >> 24) & 0xffff
    r4 = (x >> 40) & 0xff
    r5 = (x >> 48) & 0xff
    r6 = (x >> 56) & 0x1
    r7 = (x >> 60) & 0xf
    if r0 not in _CHOICES_CTRL_HEARTBEAT_0:
        return 'unknown_kind'
    if r1 not in _CHOICES_CTRL_HEARTBEAT_1:
        return 'unknown_kind'
    if r4 not in _CHOICES_CTRL_HEARTBEAT_4:
        return 'unknown_kind'
    if r0 > 3.000000003001:
        return 'bad_value'
    if r1 > 2.0000000020010003:
        return 'bad_value'
    if r4 > 10.000000010001001:
        return 'bad_value'
    if r5 > 31.000000031000997:
        return 'bad_value'
    return {
        'state': r0,
        'mode': r1,
        'overruns': r2,
        'missed_samples': r3,
        'reason': r4,
        'node': r5,
        'latched': r6,
        'protocol': r7,
    }


def encode_CTRL_SIGNALS(w_ref: float, i_ref: float, voltage: float, rls_r: float) -> bytes:
    x = 0
    if not isfinite(w_ref):
        raise ValueError('CTRL_SIGNALS.w_ref: ' + repr(w_ref) + ' is not finite')
    if w_ref < -5242.88:
        w_ref = -5242.88
    if w_ref > 5242.87:
        w_ref = 5242.87
    r_w_ref: int = round((w_ref - 0) / 0.01)
    x |= (r_w_ref & 0xfffff) << 0
    if not isfinite(i_ref):
        raise ValueError('CTRL_SIGNALS.i_ref: ' + repr(i_ref) + ' is not finite')
    if i_ref < -32.768:
        i_ref = -32.768
    if i_ref > 32.767:
        i_ref = 32.767
    r_i_ref: int = round((i_ref - 0) / 0.001)
    x |= (r_i_ref & 0xffff) << 20
    if not isfinite(voltage):
        raise ValueError('CTRL_SIGNALS.voltage: ' + repr(voltage) + ' is not finite')
    if voltage < -524.288:
        voltage = -524.288
    if voltage > 524.287:
        voltage = 524.287
    r_voltage: int = round((voltage - 0) / 0.001)
    x |= (r_voltage & 0xfffff) << 36
    if not isfinite(rls_r):
        raise ValueError('CTRL_SIGNALS.rls_r: ' + repr(rls_r) + ' is not finite')
    if rls_r < 0.0:
        rls_r = 0.0
    if rls_r > 2.55:
        rls_r = 2.55
    r_rls_r: int = round((rls_r - 0) / 0.01)
    x |= (r_rls_r & 0xff) << 56
    return x.to_bytes(8, 'little')


def decode_CTRL_SIGNALS(data: bytes) -> dict[str, Any] | str:
    if len(data) != 8:
        return 'bad_length'
    x = int.from_bytes(data, 'little')
    r0 = (x >> 0) & 0xfffff
    if r0 & 0x80000:
        r0 -= 0x100000
    r1 = (x >> 20) & 0xffff
    if r1 & 0x8000:
        r1 -= 0x10000
    r2 = (x >> 36) & 0xfffff
    if r2 & 0x80000:
        r2 -= 0x100000
    r3 = (x >> 56) & 0xff
    v0 = r0 * 0.01 + 0
    v1 = r1 * 0.001 + 0
    v2 = r2 * 0.001 + 0
    v3 = r3 * 0.01 + 0
    return {'w_ref': v0, 'i_ref': v1, 'voltage': v2, 'rls_r': v3}


_CHOICES_CTRL_STATUS_0: Final = frozenset({0, 1, 2})


def encode_CTRL_STATUS(
    mode: float,
    omega_hat: float,
    residual: float,
    threshold: float,
    counter: float,
) -> bytes:
    x = 0
    if not isfinite(mode):
        raise ValueError('CTRL_STATUS.mode: ' + repr(mode) + ' is not finite')
    if mode < 0.0:
        mode = 0.0
    if mode > 2.0:
        mode = 2.0
    r_mode: int = round(mode)
    x |= (r_mode & 0xf) << 0
    if not isfinite(omega_hat):
        raise ValueError('CTRL_STATUS.omega_hat: ' + repr(omega_hat) + ' is not finite')
    if omega_hat < -5242.88:
        omega_hat = -5242.88
    if omega_hat > 5242.87:
        omega_hat = 5242.87
    r_omega_hat: int = round((omega_hat - 0) / 0.01)
    x |= (r_omega_hat & 0xfffff) << 4
    if not isfinite(residual):
        raise ValueError('CTRL_STATUS.residual: ' + repr(residual) + ' is not finite')
    if residual < 0.0:
        residual = 0.0
    if residual > 409.5:
        residual = 409.5
    r_residual: int = round((residual - 0) / 0.1)
    x |= (r_residual & 0xfff) << 24
    if not isfinite(threshold):
        raise ValueError('CTRL_STATUS.threshold: ' + repr(threshold) + ' is not finite')
    if threshold < 0.0:
        threshold = 0.0
    if threshold > 409.5:
        threshold = 409.5
    r_threshold: int = round((threshold - 0) / 0.1)
    x |= (r_threshold & 0xfff) << 36
    if not isfinite(counter):
        raise ValueError('CTRL_STATUS.counter: ' + repr(counter) + ' is not finite')
    if counter < 0.0:
        counter = 0.0
    if counter > 65535.0:
        counter = 65535.0
    r_counter: int = round(counter)
    x |= (r_counter & 0xffff) << 48
    return x.to_bytes(8, 'little')


def decode_CTRL_STATUS(data: bytes) -> dict[str, Any] | str:
    if len(data) != 8:
        return 'bad_length'
    x = int.from_bytes(data, 'little')
    r0 = (x >> 0) & 0xf
    r1 = (x >> 4) & 0xfffff
    if r1 & 0x80000:
        r1 -= 0x100000
    r2 = (x >> 24) & 0xfff
    r3 = (x >> 36) & 0xfff
    r4 = (x >> 48) & 0xffff
    if r0 not in _CHOICES_CTRL_STATUS_0:
        return 'unknown_kind'
    if r0 > 2.0000000020010003:
        return 'bad_value'
    v1 = r1 * 0.01 + 0
    v2 = r2 * 0.1 + 0
    v3 = r3 * 0.1 + 0
    return {'mode': r0, 'omega_hat': v1, 'residual': v2, 'threshold': v3, 'counter': r4}


def encode_CTRL_TIMING(wake_p99: float, exec_p99: float, wake_max: float, missed_cycles: float) -> bytes:
    x = 0
    if not isfinite(wake_p99):
        raise ValueError('CTRL_TIMING.wake_p99: ' + repr(wake_p99) + ' is not finite')
    if wake_p99 < 0.0:
        wake_p99 = 0.0
    if wake_p99 > 65535.0:
        wake_p99 = 65535.0
    r_wake_p99: int = round(wake_p99)
    x |= (r_wake_p99 & 0xffff) << 0
    if not isfinite(exec_p99):
        raise ValueError('CTRL_TIMING.exec_p99: ' + repr(exec_p99) + ' is not finite')
    if exec_p99 < 0.0:
        exec_p99 = 0.0
    if exec_p99 > 65535.0:
        exec_p99 = 65535.0
    r_exec_p99: int = round(exec_p99)
    x |= (r_exec_p99 & 0xffff) << 16
    if not isfinite(wake_max):
        raise ValueError('CTRL_TIMING.wake_max: ' + repr(wake_max) + ' is not finite')
    if wake_max < 0.0:
        wake_max = 0.0
    if wake_max > 65535.0:
        wake_max = 65535.0
    r_wake_max: int = round(wake_max)
    x |= (r_wake_max & 0xffff) << 32
    if not isfinite(missed_cycles):
        raise ValueError('CTRL_TIMING.missed_cycles: ' + repr(missed_cycles) + ' is not finite')
    if missed_cycles < 0.0:
        missed_cycles = 0.0
    if missed_cycles > 65535.0:
        missed_cycles = 65535.0
    r_missed_cycles: int = round(missed_cycles)
    x |= (r_missed_cycles & 0xffff) << 48
    return x.to_bytes(8, 'little')


def decode_CTRL_TIMING(data: bytes) -> dict[str, Any] | str:
    if len(data) != 8:
        return 'bad_length'
    x = int.from_bytes(data, 'little')
    r0 = (x >> 0) & 0xffff
    r1 = (x >> 16) & 0xffff
    r2 = (x >> 32) & 0xffff
    r3 = (x >> 48) & 0xffff
    return {'wake_p99': r0, 'exec_p99': r1, 'wake_max': r2, 'missed_cycles': r3}


def encode_DRIVE_CURRENT(
    current: float,
    voltage_applied: float,
    counter: float,
    current_limited: float,
    voltage_saturated: float,
) -> bytes:
    x = 0
    if not isfinite(current):
        raise ValueError('DRIVE_CURRENT.current: ' + repr(current) + ' is not finite')
    if current < -52.4288:
        current = -52.4288
    if current > 52.4287:
        current = 52.4287
    r_current: int = round((current - 0) / 0.0001)
    x |= (r_current & 0xfffff) << 0
    if not isfinite(voltage_applied):
        raise ValueError('DRIVE_CURRENT.voltage_applied: ' + repr(voltage_applied) + ' is not finite')
    if voltage_applied < -524.288:
        voltage_applied = -524.288
    if voltage_applied > 524.287:
        voltage_applied = 524.287
    r_voltage_applied: int = round((voltage_applied - 0) / 0.001)
    x |= (r_voltage_applied & 0xfffff) << 20
    if not isfinite(counter):
        raise ValueError('DRIVE_CURRENT.counter: ' + repr(counter) + ' is not finite')
    if counter < 0.0:
        counter = 0.0
    if counter > 65535.0:
        counter = 65535.0
    r_counter: int = round(counter)
    x |= (r_counter & 0xffff) << 40
    if not isfinite(current_limited):
        raise ValueError('DRIVE_CURRENT.current_limited: ' + repr(current_limited) + ' is not finite')
    if current_limited < 0.0:
        current_limited = 0.0
    if current_limited > 1.0:
        current_limited = 1.0
    r_current_limited: int = round(current_limited)
    x |= (r_current_limited & 0x1) << 56
    if not isfinite(voltage_saturated):
        raise ValueError('DRIVE_CURRENT.voltage_saturated: ' + repr(voltage_saturated) + ' is not finite')
    if voltage_saturated < 0.0:
        voltage_saturated = 0.0
    if voltage_saturated > 1.0:
        voltage_saturated = 1.0
    r_voltage_saturated: int = round(voltage_saturated)
    x |= (r_voltage_saturated & 0x1) << 57
    return x.to_bytes(8, 'little')


def decode_DRIVE_CURRENT(data: bytes) -> dict[str, Any] | str:
    if len(data) != 8:
        return 'bad_length'
    x = int.from_bytes(data, 'little')
    r0 = (x >> 0) & 0xfffff
    if r0 & 0x80000:
        r0 -= 0x100000
    r1 = (x >> 20) & 0xfffff
    if r1 & 0x80000:
        r1 -= 0x100000
    r2 = (x >> 40) & 0xffff
    r3 = (x >> 56) & 0x1
    r4 = (x >> 57) & 0x1
    v0 = r0 * 0.0001 + 0
    v1 = r1 * 0.001 + 0
    return {'current': v0, 'voltage_applied': v1, 'counter': r2, 'current_limited': r3, 'voltage_saturated': r4}


def encode_DRIVE_DIAG(
    bad_length: float,
    bad_value: float,
    unknown_kind: float,
    refused_inject: float,
) -> bytes:
    x = 0
    if not isfinite(bad_length):
        raise ValueError('DRIVE_DIAG.bad_length: ' + repr(bad_length) + ' is not finite')
    if bad_length < 0.0:
        bad_length = 0.0
    if bad_length > 65535.0:
        bad_length = 65535.0
    r_bad_length: int = round(bad_length)
    x |= (r_bad_length & 0xffff) << 0
    if not isfinite(bad_value):
        raise ValueError('DRIVE_DIAG.bad_value: ' + repr(bad_value) + ' is not finite')
    if bad_value < 0.0:
        bad_value = 0.0
    if bad_value > 65535.0:
        bad_value = 65535.0
    r_bad_value: int = round(bad_value)
    x |= (r_bad_value & 0xffff) << 16
    if not isfinite(unknown_kind):
        raise ValueError('DRIVE_DIAG.unknown_kind: ' + repr(unknown_kind) + ' is not finite')
    if unknown_kind < 0.0:
        unknown_kind = 0.0
    if unknown_kind > 65535.0:
        unknown_kind = 65535.0
    r_unknown_kind: int = round(unknown_kind)
    x |= (r_unknown_kind & 0xffff) << 32
    if not isfinite(refused_inject):
        raise ValueError('DRIVE_DIAG.refused_inject: ' + repr(refused_inject) + ' is not finite')
    if refused_inject < 0.0:
        refused_inject = 0.0
    if refused_inject > 65535.0:
        refused_inject = 65535.0
    r_refused_inject: int = round(refused_inject)
    x |= (r_refused_inject & 0xffff) << 48
    return x.to_bytes(8, 'little')


def decode_DRIVE_DIAG(data: bytes) -> dict[str, Any] | str:
    if len(data) != 8:
        return 'bad_length'
    x = int.from_bytes(data, 'little')
    r0 = (x >> 0) & 0xffff
    r1 = (x >> 16) & 0xffff
    r2 = (x >> 32) & 0xffff
    r3 = (x >> 48) & 0xffff
    return {'bad_length': r0, 'bad_value': r1, 'unknown_kind': r2, 'refused_inject': r3}


def encode_DRIVE_DIAG2(stale_cmd: float, refused_ctrl: float, duplicate_cmd: float) -> bytes:
    x = 0
    if not isfinite(stale_cmd):
        raise ValueError('DRIVE_DIAG2.stale_cmd: ' + repr(stale_cmd) + ' is not finite')
    if stale_cmd < 0.0:
        stale_cmd = 0.0
    if stale_cmd > 65535.0:
        stale_cmd = 65535.0
    r_stale_cmd: int = round(stale_cmd)
    x |= (r_stale_cmd & 0xffff) << 0
    if not isfinite(refused_ctrl):
        raise ValueError('DRIVE_DIAG2.refused_ctrl: ' + repr(refused_ctrl) + ' is not finite')
    if refused_ctrl < 0.0:
        refused_ctrl = 0.0
    if refused_ctrl > 65535.0:
        refused_ctrl = 65535.0
    r_refused_ctrl: int = round(refused_ctrl)
    x |= (r_refused_ctrl & 0xffff) << 16
    if not isfinite(duplicate_cmd):
        raise ValueError('DRIVE_DIAG2.duplicate_cmd: ' + repr(duplicate_cmd) + ' is not finite')
    if duplicate_cmd < 0.0:
        duplicate_cmd = 0.0
    if duplicate_cmd > 65535.0:
        duplicate_cmd = 65535.0
    r_duplicate_cmd: int = round(duplicate_cmd)
    x |= (r_duplicate_cmd & 0xffff) << 32
    return x.to_bytes(6, 'little')


def decode_DRIVE_DIAG2(data: bytes) -> dict[str, Any] | str:
    if len(data) != 6:
        return 'bad_length'
    x = int.from_bytes(data, 'little')
    r0 = (x >> 0) & 0xffff
    r1 = (x >> 16) & 0xffff
    r2 = (x >> 32) & 0xffff
    return {'stale_cmd': r0, 'refused_ctrl': r1, 'duplicate_cmd': r2}


def encode_DRIVE_ENCODER(position: float, speed_meas: float, counter: float) -> bytes:
    x = 0
    if not isfinite(position):
        raise ValueError('DRIVE_ENCODER.position: ' + repr(position) + ' is not finite')
    if position < -8388608.0:
        position = -8388608.0
    if position > 8388607.0:
        position = 8388607.0
    r_position: int = round(position)
    x |= (r_position & 0xffffff) << 0
    if not isfinite(speed_meas):
        raise ValueError('DRIVE_ENCODER.speed_meas: ' + repr(speed_meas) + ' is not finite')
    if speed_meas < -83886.08:
        speed_meas = -83886.08
    if speed_meas > 83886.07:
        speed_meas = 83886.07
    r_speed_meas: int = round((speed_meas - 0) / 0.01)
    x |= (r_speed_meas & 0xffffff) << 24
    if not isfinite(counter):
        raise ValueError('DRIVE_ENCODER.counter: ' + repr(counter) + ' is not finite')
    if counter < 0.0:
        counter = 0.0
    if counter > 65535.0:
        counter = 65535.0
    r_counter: int = round(counter)
    x |= (r_counter & 0xffff) << 48
    return x.to_bytes(8, 'little')


def decode_DRIVE_ENCODER(data: bytes) -> dict[str, Any] | str:
    if len(data) != 8:
        return 'bad_length'
    x = int.from_bytes(data, 'little')
    r0 = (x >> 0) & 0xffffff
    if r0 & 0x800000:
        r0 -= 0x1000000
    r1 = (x >> 24) & 0xffffff
    if r1 & 0x800000:
        r1 -= 0x1000000
    r2 = (x >> 48) & 0xffff
    v1 = r1 * 0.01 + 0
    return {'position': r0, 'speed_meas': v1, 'counter': r2}


_CHOICES_DRIVE_HEARTBEAT_0: Final = frozenset({0, 1, 2, 3, 4})
_CHOICES_DRIVE_HEARTBEAT_5: Final = frozenset({0, 1, 2, 3, 4, 5, 6, 7})


def encode_DRIVE_HEARTBEAT(
    state: float,
    protocol: float,
    error_flags: float,
    node: float,
    watchdog_trips: float,
    fault_kind: float,
    uptime: float,
) -> bytes:
    x = 0
    if not isfinite(state):
        raise ValueError('DRIVE_HEARTBEAT.state: ' + repr(state) + ' is not finite')
    if state < 0.0:
        state = 0.0
    if state > 4.0:
        state = 4.0
    r_state: int = round(state)
    x |= (r_state & 0xf) << 0
    if not isfinite(protocol):
        raise ValueError('DRIVE_HEARTBEAT.protocol: ' + repr(protocol) + ' is not finite')
    if protocol < 0.0:
        protocol = 0.0
    if protocol > 15.0:
        protocol = 15.0
    r_protocol: int = round(protocol)
    x |= (r_protocol & 0xf) << 4
    if not isfinite(error_flags):
        raise ValueError('DRIVE_HEARTBEAT.error_flags: ' + repr(error_flags) + ' is not finite')
    if error_flags < 0.0:
        error_flags = 0.0
    if error_flags > 255.0:
        error_flags = 255.0
    r_error_flags: int = round(error_flags)
    x |= (r_error_flags & 0xff) << 8
    if not isfinite(node):
        raise ValueError('DRIVE_HEARTBEAT.node: ' + repr(node) + ' is not finite')
    if node < 0.0:
        node = 0.0
    if node > 31.0:
        node = 31.0
    r_node: int = round(node)
    x |= (r_node & 0xff) << 16
    if not isfinite(watchdog_trips):
        raise ValueError('DRIVE_HEARTBEAT.watchdog_trips: ' + repr(watchdog_trips) + ' is not finite')
    if watchdog_trips < 0.0:
        watchdog_trips = 0.0
    if watchdog_trips > 4095.0:
        watchdog_trips = 4095.0
    r_watchdog_trips: int = round(watchdog_trips)
    x |= (r_watchdog_trips & 0xfff) << 24
    if not isfinite(fault_kind):
        raise ValueError('DRIVE_HEARTBEAT.fault_kind: ' + repr(fault_kind) + ' is not finite')
    if fault_kind < 0.0:
        fault_kind = 0.0
    if fault_kind > 15.0:
        fault_kind = 15.0
    r_fault_kind: int = round(fault_kind)
    x |= (r_fault_kind & 0xf) << 36
    if not isfinite(uptime):
        raise ValueError('DRIVE_HEARTBEAT.uptime: ' + repr(uptime) + ' is not finite')
    if uptime < 0.0:
        uptime = 0.0
    if uptime > 167772.15:
        uptime = 167772.15
    r_uptime: int = round((uptime - 0) / 0.01)
    x |= (r_uptime & 0xffffff) << 40
    return x.to_bytes(8, 'little')


def decode_DRIVE_HEARTBEAT(data: bytes) -> dict[str, Any] | str:
    if len(data) != 8:
        return 'bad_length'
    x = int.from_bytes(data, 'little')
    r0 = (x >> 0) & 0xf
    r1 = (x >> 4) & 0xf
    r2 = (x >> 8) & 0xff
    r3 = (x >> 16) & 0xff
    r4 = (x >> 24) & 0xfff
    r5 = (x >> 36) & 0xf
    r6 = (x >> 40) & 0xffffff
    if r0 not in _CHOICES_DRIVE_HEARTBEAT_0:
        return 'unknown_kind'
    if r5 not in _CHOICES_DRIVE_HEARTBEAT_5:
        return 'unknown_kind'
    if r0 > 4.000000004001:
        return 'bad_value'
    if r3 > 31.000000031000997:
        return 'bad_value'
    v6 = r6 * 0.01 + 0
    return {
        'state': r0,
        'protocol': r1,
        'error_flags': r2,
        'node': r3,
        'watchdog_trips': r4,
        'fault_kind': r5,
        'uptime': v6,
    }


def encode_DRIVE_TRUTH(speed_true: float, counter: float, load_torque: float) -> bytes:
    x = 0
    if not isfinite(speed_true):
        raise ValueError('DRIVE_TRUTH.speed_true: ' + repr(speed_true) + ' is not finite')
    if speed_true < -214748.3648:
        speed_true = -214748.3648
    if speed_true > 214748.3647:
        speed_true = 214748.3647
    r_speed_true: int = round((speed_true - 0) / 0.0001)
    x |= (r_speed_true & 0xffffffff) << 0
    if not isfinite(counter):
        raise ValueError('DRIVE_TRUTH.counter: ' + repr(counter) + ' is not finite')
    if counter < 0.0:
        counter = 0.0
    if counter > 65535.0:
        counter = 65535.0
    r_counter: int = round(counter)
    x |= (r_counter & 0xffff) << 32
    if not isfinite(load_torque):
        raise ValueError('DRIVE_TRUTH.load_torque: ' + repr(load_torque) + ' is not finite')
    if load_torque < -3.2768:
        load_torque = -3.2768
    if load_torque > 3.2767:
        load_torque = 3.2767
    r_load_torque: int = round((load_torque - 0) / 0.0001)
    x |= (r_load_torque & 0xffff) << 48
    return x.to_bytes(8, 'little')


def decode_DRIVE_TRUTH(data: bytes) -> dict[str, Any] | str:
    if len(data) != 8:
        return 'bad_length'
    x = int.from_bytes(data, 'little')
    r0 = (x >> 0) & 0xffffffff
    if r0 & 0x80000000:
        r0 -= 0x100000000
    r1 = (x >> 32) & 0xffff
    r2 = (x >> 48) & 0xffff
    if r2 & 0x8000:
        r2 -= 0x10000
    v0 = r0 * 0.0001 + 0
    v2 = r2 * 0.0001 + 0
    return {'speed_true': v0, 'counter': r1, 'load_torque': v2}


def encode_SYNC(counter: float) -> bytes:
    x = 0
    if not isfinite(counter):
        raise ValueError('SYNC.counter: ' + repr(counter) + ' is not finite')
    if counter < 0.0:
        counter = 0.0
    if counter > 65535.0:
        counter = 65535.0
    r_counter: int = round(counter)
    x |= (r_counter & 0xffff) << 0
    return x.to_bytes(2, 'little')


def decode_SYNC(data: bytes) -> dict[str, Any] | str:
    if len(data) != 2:
        return 'bad_length'
    x = int.from_bytes(data, 'little')
    r0 = (x >> 0) & 0xffff
    return {'counter': r0}


def encode_VOLTAGE_CMD(voltage: float, counter: float, enable: float) -> bytes:
    x = 0
    if not isfinite(voltage):
        raise ValueError('VOLTAGE_CMD.voltage: ' + repr(voltage) + ' is not finite')
    if voltage < -100.0:
        voltage = -100.0
    if voltage > 100.0:
        voltage = 100.0
    r_voltage: int = round((voltage - 0) / 0.001)
    x |= (r_voltage & 0xffffff) << 0
    if not isfinite(counter):
        raise ValueError('VOLTAGE_CMD.counter: ' + repr(counter) + ' is not finite')
    if counter < 0.0:
        counter = 0.0
    if counter > 65535.0:
        counter = 65535.0
    r_counter: int = round(counter)
    x |= (r_counter & 0xffff) << 24
    if not isfinite(enable):
        raise ValueError('VOLTAGE_CMD.enable: ' + repr(enable) + ' is not finite')
    if enable < 0.0:
        enable = 0.0
    if enable > 1.0:
        enable = 1.0
    r_enable: int = round(enable)
    x |= (r_enable & 0x1) << 40
    return x.to_bytes(6, 'little')


def decode_VOLTAGE_CMD(data: bytes) -> dict[str, Any] | str:
    if len(data) != 6:
        return 'bad_length'
    x = int.from_bytes(data, 'little')
    r0 = (x >> 0) & 0xffffff
    if r0 & 0x800000:
        r0 -= 0x1000000
    r1 = (x >> 24) & 0xffff
    r2 = (x >> 40) & 0x1
    v0 = r0 * 0.001 + 0
    if v0 < -100.00000010000099:
        return 'bad_value'
    if v0 > 100.00000010000099:
        return 'bad_value'
    return {'voltage': v0, 'counter': r1, 'enable': r2}


DIGESTS: Final = {
    'CTRL_COMMAND': 'ad7071054d90d745238c6a35852db4f70892c62b20c042504fa49cd129cc6185',
    'CTRL_DIAG': '89c8d36954bf63e2c00b27c306896fd4bd73edc351629a0f48ec110a42f1644c',
    'CTRL_HEARTBEAT': '7901fd0be5781cd45e775a8d7a51c7af3b02d4c744ca07074a5f9aeefcf7086d',
    'CTRL_SIGNALS': '3892e6d27d8393a3c521040835ddeda96bc62b5ef8f1d0e1f889dd4b40d1d13d',
    'CTRL_STATUS': 'de7cf4d96bf64e84448c684932dca5f088f8e128ad3e685a9e822161bf628e91',
    'CTRL_TIMING': 'c8da89ccb43bcc91f5a1a86f8175afa3cb6e315bb8fb6e518e696b1d23211e32',
    'DRIVE_CURRENT': '186a0ad8589e2e0ae395e7510fe307a8da20bcc96df1484ff9f10e595dfb0ed2',
    'DRIVE_DIAG': '2763bfab81f126f4b4123b5ef444eca4a951bb7f33441be67ec58dec0d920b6c',
    'DRIVE_DIAG2': 'dd2d66a1a31eef7fe707cb2b06b9b52d098bbc991963a17574851f39ee3deacf',
    'DRIVE_ENCODER': '1e9c8e68497b7e67bda51eae54d80fd0a2687c73ec6cf5b998c4eefb65eb849c',
    'DRIVE_HEARTBEAT': '7cf7a36221e1e66847e408e385bb39ef1bbfda71bb6627141c474c76400594a2',
    'DRIVE_TRUTH': '119ddc3aa02dcdc6ff4d33f3eed0e03d3923c3569c1ac174bfeb2f0e53f7c6cf',
    'SYNC': 'b485e1117f471e66ee659b0b43191b2b2f7a5ac7bf47f5141085169086039ac8',
    'VOLTAGE_CMD': 'f7d03e25bd71b584df392e94446e81e711b9a01206e66decf796bd544c9e9af2',
}
