"""Renderings of the harness report (:func:`constraint_lab.harness.run_report`).

Each module turns the JSON document into one format: :mod:`.terminal` (table and progress
bar), :mod:`.json_report`, :mod:`.markdown`, :mod:`.html` (with :mod:`.plots`), :mod:`.junit`.
Every renderer is a pure ``render(doc) -> str``; files are written atomically by the caller.
"""
