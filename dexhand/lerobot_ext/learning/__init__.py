"""The learning benchmark: record demonstrations, train policies, evaluate them, report.

``presets`` says what one run does (tasks, demonstrations, policies, budgets), ``stages`` runs
each step with lerobot's own scripts (record, train, eval) and the env's reference policies
(expert, blind), ``benchmark`` strings them together with a resumable cache, ``report`` writes
``learning.json``, ``learning.md`` and the plots. ``dexhand benchmark learning`` and
``make bench-learning`` are the entry points; ``dexhand demo`` runs a small preset of it.
"""
