"""The web service (``talkinghead serve``): a REST API over the application layer, as the command line
is a shell over it: the configured speakers, a video or a timeline of a text, guarded (a bearer token,
request size limits, a bounded render queue) and logged one JSON line per request.

Import rule: ``server`` imports only ``app`` (and the base: the version, the error types); nothing in
the library imports it (``cli`` starts it).
"""
