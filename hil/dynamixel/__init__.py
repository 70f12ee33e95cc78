"""Dynamixel X-series bus on the official dynamixel-sdk (Protocol 2.0).

Modules: ``control_table`` (registers per model as data), ``units`` (ticks <-> rad,
velocity units <-> rad/s), ``config`` (firmware config files -> validated frozen
objects), ``errors`` (typed exceptions), ``bus`` (the bus itself).

The API the runtime's dynamixel backend uses (all angles rad, speeds rad/s, arrays
``(n_joints,)`` in the rig description's canonical joint order)::

    from dynamixel_sdk import PortHandler
    from hil.dynamixel.bus import DynamixelBus
    from hil.dynamixel.config import load_firmware_config

    config = load_firmware_config()                 # hil/firmware_configs/bus.yaml, validated
    bus = DynamixelBus(config, PortHandler("/dev/ttyUSB0"))   # or any PortHandler
    with bus:                                       # closes the port on every exit
        infos = bus.connect()                       # open, ping, check models; moves nothing
        bus.verify_config()                         # or bus.apply_config() (torque off first)
        bus.set_torque(True)                        # goals := present, torque on, Bus Watchdog last
        sent = bus.write_goal_positions(q)          # one sync write; returns goals sent (clamped)
        state = bus.read_state()                    # one (fast) sync read -> BusState
        bus.raise_for_alerts(state)                 # HardwareAlertError if any servo latched one
        bus.set_torque(False)                       # torque off, watchdog off

- ``connect(scan_for_unexpected=True) -> dict[joint, ServoInfo]``: raises
  ``ServoMismatchError`` naming each missing servo, wrong model and unexpected ID.
  Fast Sync Read is used when configured and every servo's firmware has it (v45+).
- ``read_state(persist_s=None) -> BusState(positions, velocities, hardware_errors,
  timestamp_ns)``: Present Velocity + Present Position (addresses 128..135) of all
  servos in one read; a servo whose status carries the Alert bit gets its Hardware Error
  Status read too. It waits ``reply_timeout_ms`` for the first byte of the replies (the
  SDK's formula with the latency ``connect`` measured, ``latency_ms``), then
  ``rest_timeout_ms`` for the rest; with ``persist_s`` a failing read is retried beyond
  ``retries`` while one more try still ends within ``persist_s``.
- ``isolate(servo_id)``: torque off on that servo alone (a sync write, no reply to wait
  for) and leave it out of the per-tick reads (NaN) and writes (``isolated``).
- ``write_goal_positions(q) -> np.ndarray``: rounds to ticks, clamps to each servo's
  position limits, sends one sync write; ``ValueError`` (nothing sent) for a wrong
  shape or a non-finite value.
- ``set_torque(enabled)``, ``broadcast_torque_off()`` (one packet every servo obeys),
  ``reboot(servo_id) -> ServoInfo`` (waits until it answers again),
  ``read_hardware_errors() -> dict[joint, int]``, ``read_register``/``write_register``.
- ``stats``: ``BusStats`` counters (transfers, retries, timeouts, corrupt, status errors,
  alerts, fast-read fallbacks). Each transfer is tried ``1 + retries`` times (bus file);
  a status error other than a CRC error is not retried.

Errors (``hil.dynamixel.errors``), each naming servo (joint and ID) and cause:
``CommTimeoutError``, ``CorruptPacketError``, ``StatusPacketError`` (error byte
decoded), ``HardwareAlertError`` (Hardware Error Status decoded), ``TransferError``
(a many-servo transfer), ``ServoMismatchError``, ``VerifyError``, ``PortError``,
``FirmwareConfigError`` (file, servo and field). All derive from ``DynamixelError``.

Units: the firmware applies direction (Drive Mode bit 0) and zero offset (Homing
Offset), so the host's conversion is ``rad = (ticks - 2048) * 2*pi/4096``.
The Bus Watchdog (``bus_watchdog_ms``) makes the servos stop by themselves when the
host stops talking for that long: call ``read_state``/``write_goal_positions`` every tick.
"""
