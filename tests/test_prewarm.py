"""The test suite's prewarm (``tests/prewarm.py``) names warm-ups that exist: a renamed or moved
``warmup`` would otherwise only show as a line in the pytest header and a slower suite."""

from __future__ import annotations

import importlib

from prewarm import STAGES


def test_every_prewarm_target_is_a_callable_warmup():
    targets = [t for stage in STAGES for part in stage for t in part]
    assert len(targets) == len(set(targets)), "a warm-up listed twice compiles nothing new"
    for target in targets:
        module, function = target.split(":")
        assert callable(getattr(importlib.import_module(module), function)), target
