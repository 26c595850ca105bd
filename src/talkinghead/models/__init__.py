"""Speaker-level models of the unit selection, computed from a database's features: the phone
distance matrix ``M`` of the target cost (Eq. 2.2), the visual feature vectors and weights of the
concatenation cost (Eq. 2.3–2.4) and the switching matrix between expressions (Eq. 3.1–3.2).

Import rule: ``models`` imports ``errors`` and ``vision`` (the features it is computed from), never
``speech`` (the phone set and the phone → viseme map are parameters), ``database`` or anything above.
"""
