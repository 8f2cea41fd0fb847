"""Package data of histact (``histact.configs``): the default model, the muscle map, the scale
setups and the default study config, read through :mod:`histact.resources`."""
