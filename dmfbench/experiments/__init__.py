"""Experiments: runs as specs and folders, primitives, jobs, grids on local cores or Ray.

A run's identity and folder (``spec``, ``rundir``), training one run to its checkpoints
(``trainer``), the primitives TL and DMF read (``primitives``), jobs and their workers
(``jobs``, ``worker``), grids and their backends (``grid``, ``backends``), evaluation, rendering
and the transfer matrix (``evaluate``, ``render``, ``transfer``), and what a folder's state is
(``status``). It writes records; ``dmfbench.analysis`` reads them.
"""
