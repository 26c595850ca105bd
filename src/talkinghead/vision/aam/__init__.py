"""Active Appearance Model of the lips: the landmark scheme, the model, fitting, and training-set
refinement (thesis sec. 2.3.1, Eq. 2.8–2.11).

* :mod:`.scheme`: the 20 lip landmarks of Fig. 2.9 and the lip heights measured from them;
* :mod:`.model`: the joint shape and texture model and its building;
* :mod:`.fitting`: the search of a model in mouth images (fixed Jacobian), the settling of closed lips;
* :mod:`.training`: choosing the training mouths, the iterative refinement of their landmarks and the
  accuracy protocol.
"""
