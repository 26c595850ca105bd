"""Computer vision of the analysis (thesis sec. 2.2.1): video decoding, face landmarks, head pose,
and the "textured 3D mask" normalization of the lower face and its inverse.

The geometry chain is ``video`` → ``landmarks`` → ``pose`` → ``normalize``; each stage takes and
returns plain frozen dataclasses of numpy arrays. This package never imports ``talkinghead.speech``.
"""
