"""Error types shared by every stage.

Every failure caused by what a user gave us (a file, a text, an option) is an :class:`InputError`:
its message names the input and says what to do. The CLI turns it into exit code 2, the server
into a 4xx answer. Anything else is a bug.
"""


class TalkingHeadError(Exception):
    """Base class of all errors raised on purpose by talkinghead."""


class InputError(TalkingHeadError):
    """A user input is missing, malformed or unusable; the message says which and what to do."""
