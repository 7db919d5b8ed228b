"""pyserial URL handlers for the simulated hardware (pyserial finds them by ``protocol_<scheme>``).

The package declares itself under the ``rhex.serial_url_handlers`` entry point (``pyproject.toml``);
the robot's port adds every declared package to ``serial.protocol_handler_packages`` when a URL is
opened, so the robot never names the simulator.
"""
