"""nvp-hri: command a robot arm with voice and pointing, on objects no detector was trained on.

The pipeline, one subpackage per stage: ``language``/``intent`` (verbal commands and fusion),
``perception`` (cameras, zero-shot segmentation, Γ), ``posture`` (skeleton, pointing ray, target),
``planning`` (action language, planners), ``safety`` (cross-check), ``robots`` (execution),
``sim`` (the simulated cell and operator), ``feedback`` (pictures), ``app`` (the one interaction loop:
``demo``, ``run``, simulated study participants), ``bench`` (``nvp-hri bench``, on top of everything) and
``cli``.

Importing this package imports no heavy backend (PyBullet, torch, ...); each is loaded when built.
"""

__version__ = "0.1.0"
