"""The Dynamixel XL-320: unit conversions at the device edge, Protocol 2.0, the control table, the driver."""
