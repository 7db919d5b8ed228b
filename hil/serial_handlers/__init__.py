"""pyserial URL handlers for the simulated hardware (pyserial finds them by ``protocol_<scheme>``).

``firmware_py.xl320.port`` adds this package to ``serial.protocol_handler_packages`` by name;
it is imported only when a ``rhexsim://`` URL is opened.
"""
