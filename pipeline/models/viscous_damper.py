"""A motion-driven viscous damper: velocity or displacement in, force out.

.. math:: F = c_0 \\dot x + k_0 x + f_0 ,

params ``[c0, k0, f0]``, no state of its own (the shared superset kernel integrates the
hysteretic variable and the travel of its augmentations, which feed nothing back here). The
nominal of the gap diagnosis on damper records (:mod:`pipeline.models.effects_motion`, which
simulates it and its augmentations with one kernel): a force offset ``f0`` rather than an origin
``x0``, because a damper's force carries a static offset that ``k0 x0`` cannot give when ``k0`` is
near zero. The record gives the velocity or the displacement; the other is derived as for every
motion-driven family (:mod:`pipeline.models.inputs`: a displacement integrated from a velocity is
detrended, its origin absorbed by ``f0``).
"""

from pipeline.models.effects import get_augmented

MODEL = get_augmented("viscous_damper")
simulate = MODEL.simulate
cost = MODEL.cost
