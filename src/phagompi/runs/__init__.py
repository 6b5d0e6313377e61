"""The run workflows as library code: a run, its resume, the A_full reference and a sweep.

Between ``io/`` (the files) and ``commands/`` (the command line): :func:`~phagompi.runs.run.run_scene`
and :func:`~phagompi.runs.resume.resume_run` are what ``phagompi run``/``resume`` and
:mod:`phagompi.api` call."""
