"""The robot: its description and its mechanics.

``model`` (the frozen `RobotModel` and `load_model`), its loaders ``urdf`` and ``modelfile``, ``meshes``
(collision meshes and their bounding primitives), ``spatial`` (rotations and transforms), ``kinematics``,
``dynamics`` (Kane's method, the base wrench) and ``kernels`` (the same, generated and compiled per model).

May import: ``ftcollide.base`` only.
"""
