"""Evaluation against ground truth (``evaluate``) and the report folder (markdown, HTML, figures, events.mcap).

May import: ``ftcollide.stages``, ``ftcollide.io``, ``ftcollide.robot`` and ``ftcollide.base``; not ``ftcollide.sim``.
"""
