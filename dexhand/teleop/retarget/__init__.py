"""Optimisation-based retargeting of human hand keypoints to robot joint angles (eq. (1)).

Import from the modules (import path = file path): ``retarget.retargeter`` (the
``Retargeter`` facade; its docstring describes the method and every module of this package),
``retarget.config`` (``RetargetConfig``, ``load_retarget_config``) and ``retarget.metrics``.
"""
