"""The test bed's domain vocabulary, free of wire formats, I/O and the web: the messages UAV
agents, the GCS and the environment exchange (``messages``: entity IDs, flight modes, the
message dataclasses), levels of interoperability (``loi``) and session seats (``seat``).

Every layer speaks it — sim, stanag, comms, portal, viz — and it imports none of them.
"""
