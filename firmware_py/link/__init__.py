"""The robot's end of the laptop link: the server that answers requests (protocol in ``shared.link``)."""
