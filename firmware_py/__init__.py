"""The onboard runtime of the MiniRHex: servo bus, power sampling, gait link and control loop.

Light by design: it imports nothing of numpy, torch or mujoco, and the optional robot libraries
(dynamixel-sdk, pyserial, smbus2, python-can) only where a command needs them.
"""
