"""The method, in the order data flows.

``derivatives`` → ``compensate`` (bias, gravity, inertia) → ``detect`` → ``locate`` (with ``geometry``, the
lines of action and surfaces); ``stream`` drives detection and localization chunk by chunk, ``events`` turns
the result into the events document, ``identify`` calibrates the inertial parameters.

May import: ``ftcollide.robot``, ``ftcollide.io`` and ``ftcollide.base``.
"""
