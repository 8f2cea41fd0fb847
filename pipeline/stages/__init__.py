"""The pipeline's stages, each in one shape.

A stage module (``histact.stages.ik``, ...) holds

* ``<Stage>Settings``: a frozen :class:`~histact.settings.Settings` dataclass, the only place
  where the stage's parameter names, types, units, defaults and checks live (the CLI options
  and the study config's TOML table are made from it);
* ``<Stage>Inputs``: the stage's inputs (files or objects already in memory);
* ``run(inputs, settings) -> <Stage>Result``: the computation, no file written;
* ``<Stage>Result.write(directory)``: the stage's files and its provenance record
  (:mod:`histact.provenance`), all or none.

``histact <stage>``, the Python API (:mod:`histact`) and ``histact study`` call the same
``run`` and ``write``, so they write the same files. Stage modules import their algorithms
only inside ``run``, so that building the command line stays fast.

| stage | module | algorithm |
| --- | --- | --- |
| import | :mod:`histact.stages.import_trial` | :mod:`histact.io.c3d`, :mod:`histact.importer` |
| scale | :mod:`histact.stages.scale` | :mod:`histact.algorithms.scale` |
| ik | :mod:`histact.stages.ik` | :mod:`histact.algorithms.inverse_kinematics` |
| id | :mod:`histact.stages.id` | :mod:`histact.algorithms.inverse_dynamics` |
| emg | :mod:`histact.stages.emg` | :mod:`histact.emg` |
| so | :mod:`histact.stages.so` | :mod:`histact.algorithms.static_optimization` |
| history | :mod:`histact.stages.history` | :mod:`histact.history`, :mod:`histact.plugins` |
| compare | :mod:`histact.stages.compare` | :mod:`histact.evaluation.compare` |
| report | :mod:`histact.stages.report` | :mod:`histact.evaluation.report` |
| subjects | :mod:`histact.stages.subjects` | :mod:`histact.subjects.synthetic` |
"""
