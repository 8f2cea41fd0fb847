"""The engine's algorithms, free functions of a :class:`~histact.model.Model` and whole-trial
arrays: scaling (OpenSim's ScaleTool), inverse kinematics, the coordinate filter and splines,
inverse dynamics, rigid-tendon muscle force and static optimization. The stages
(:mod:`histact.stages`) wrap them with their Settings, inputs and files."""
