"""Computer vision of the analysis (thesis sec. 2.2.1): video decoding, face landmarks, head pose,
the "textured 3D mask" normalization of the lower face and its inverse, the lip shape model (AAM) and
the appearance features (PCA).

The geometry chain is :mod:`.video` → :mod:`.landmarks` → :mod:`.pose` (:mod:`.rigid`, :mod:`.mask`)
→ :mod:`.normalize`; :mod:`.region` is the per-frame skin region of a face, :mod:`.images` and
:mod:`.pca` the mouth-image features, :mod:`.geometry` the lip measurements, :mod:`.visibility` the
teeth and tongue seen in the mouth opening, :mod:`.aam` the lip shape model. Each stage takes and returns plain frozen
dataclasses of numpy arrays.

Import rule: ``vision`` imports only its own modules (and ``errors``, ``files``, ``series``), never
``speech`` or anything built on it: the analysis brings the two together.
"""
