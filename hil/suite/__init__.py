"""The hardware-in-the-loop suite: real processes over real ptys (see ``rhex-hil suite``)."""
