"""dmfbench: reproduce and extend Deep Model Fusion RL (Wang et al., ROBIO 2019).

Importing the package registers every built-in environment variant with gymnasium.
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("dmfbench")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+unknown"

from dmfbench.envs import register_builtin as _register_builtin

_register_builtin()

__all__ = ["__version__"]
