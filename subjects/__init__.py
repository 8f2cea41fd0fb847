"""Synthetic subjects with a known truth, made by the project itself (demo, tests, issue 13's
evaluation): :mod:`histact.subjects.synthetic` (``generate_subjects``, the protocol, files)
with :mod:`~histact.subjects.settings` (every option), :mod:`~histact.subjects.cohort`,
:mod:`~histact.subjects.motion`, :mod:`~histact.subjects.dynamics`,
:mod:`~histact.subjects.muscles` and :mod:`~histact.subjects.emg`;
:mod:`~histact.subjects.model_trials` (trials computed from a model for OpenSim comparisons)."""
