"""Device drivers: one file per chip or board, each a pure codec, a backend and a frontend task.

Drivers speak only to the `seabotd.drivers.i2c.I2CBus` seam (and to serial byte streams),
so the same code runs on the float and against the emulators of `seabotd.sim`.
"""
