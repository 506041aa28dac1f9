"""The session recording: MCAP writing, reading and recovery, used by the service and replay alike.

``writer`` (chunked, compressed, indexed; readable up to its last chunk after a kill), ``reader``
(indexed or streaming, reports damage), ``recover`` (rewrite a damaged file), ``extract`` (one
test point's record for ``flutterwatch identify``).
"""
