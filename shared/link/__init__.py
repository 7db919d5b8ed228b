"""The laptop <-> robot link protocol both sides speak: transports, framing, authentication, messages, client.

Layers, bottom up: ``transport`` moves bytes (serial through pyserial, CAN through python-can, a pty
the robot creates); ``framing`` cuts the byte stream into COBS frames checked by CRC-32;
``auth`` seals and opens frame payloads with HMAC-SHA256 and a monotonic counter; ``messages``
encodes the versioned requests and replies as JSON. ``client`` (the laptop's end) puts them
together; the robot's server is ``firmware_py.link.server``. Only ``transport`` touches the OS.
"""
