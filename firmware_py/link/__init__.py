"""The laptop <-> robot link: framing, messages, authentication, transports, robot server and laptop client.

Layers, bottom up: ``transport`` moves bytes (serial through pyserial, CAN through python-can, a pty
the robot creates); ``framing`` cuts the byte stream into COBS frames checked by CRC-32;
``auth`` seals and opens frame payloads with HMAC-SHA256 and a monotonic counter; ``messages``
encodes the versioned requests and replies as JSON. ``server`` (robot) and ``client`` (laptop) put
them together. Only ``transport`` touches the OS.
"""
