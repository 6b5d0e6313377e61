"""phagompi: an MPI-distributed pseudo-spectral solver for the phase-field model of phagocytosis.

The public API (docs/api.md), importable as ``phagompi.<name>``:

* :func:`load_scene` -- a built-in scene or a TOML file, with overrides, validated;
* :func:`build_simulation` -- the simulation of a scene, without outputs;
* :func:`run` / :func:`resume` -- a run with the CLI's outputs, on one rank or under mpirun,
  returning a :class:`RunResult`;
* :func:`read_observables` -- ``observables.csv`` as a pandas DataFrame (numpy without pandas);
* :func:`read_fields` -- rho and p on the global grid from a snapshot or a checkpoint
  (:class:`Fields`).

They are loaded on first use (:mod:`phagompi.api`), so that ``import phagompi.core.grid`` does
not import MPI, h5py and the whole package.
"""

__version__ = "0.1.0"

__all__ = ["load_scene", "build_simulation", "run", "resume", "read_observables", "read_fields",
           "RunResult", "Fields", "__version__"]


def __getattr__(name):
    if name in __all__:
        from phagompi import api

        return getattr(api, name)
    raise AttributeError(f"module 'phagompi' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(__all__))
