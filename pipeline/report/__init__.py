"""Evaluation against ground truth (``evaluate``) and the report folder (markdown, HTML, figures, events.mcap).

May import: ``pipeline.stages``, ``pipeline.io``, ``pipeline.robot`` and the ground modules; not ``pipeline.sim``.
"""
