"""Live localization: the pipeline, the temporal filter, and its outputs.

- :class:`~edge.localize.pipeline.Localizer`: thumbnail -> encoding -> query -> filter;
- :class:`~edge.localize.filter.GridFilter`: HMM forward filter along routes;
- :class:`~edge.localize.broadcast.EstimateServer`: JSON lines on a UNIX socket;
- :class:`~edge.localize.speech.LiveVoice`: speech (:mod:`edge.speech`) and the helper's page (:mod:`edge.serve`);
- :func:`~edge.localize.sources.open_source`: cameras, files and synthetic walks;
- :func:`~edge.localize.live.run_live`: the loop of ``edge localize``.

Submodules are imported where used (no work at import time).
"""
