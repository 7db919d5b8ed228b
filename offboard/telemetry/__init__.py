"""The laptop's side of the robot's telemetry: reading MCAP logs (``reader``), pulling them over the
link (``pull``) and plotting them (``plot``). Record layouts: ``shared.telemetry_format``."""
