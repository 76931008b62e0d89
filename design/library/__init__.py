"""Fault library (issue 13): plan (enumeration, congruence classes, kinds, dispatch table),
jobs (one case file per micro_orbit class, incremental, parallel) and the Python reference of
the dispatch. The C package is design/codegen/library.py, the report section design/report/library.py."""
