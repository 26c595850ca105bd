"""talkinghead: a photo-realistic, expressive, image-based talking head.

After Kang Liu, "Realistic and Expressive Talking Head" (Hannover, 2011). The library is the
product; the ``talkinghead`` command and the web service are thin shells over it.
"""

from talkinghead.errors import InputError, TalkingHeadError

__version__ = "0.1.0"
__all__ = ["InputError", "TalkingHeadError", "__version__"]
