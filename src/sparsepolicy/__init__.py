"""sparsepolicy: sparse, interpretable control laws for parametric PDEs.

Importing the package registers the built-in PDEs (``ks``, ``cdr``) and their gymnasium ids
``sparsepolicy/KuramotoSivashinsky-v0`` and ``sparsepolicy/ConvectionDiffusionReaction-v0``;
:func:`register_pde` adds a user's PDE to the same registry and :func:`check_pde` checks it;
:func:`keep_freed_memory` is what every command does to glibc's allocator (a script may too).
"""

from sparsepolicy._memory import keep_freed_memory
from sparsepolicy.envs import check_pde, register_envs, register_pde

__version__ = "0.1.0"

register_envs()

__all__ = ["__version__", "check_pde", "keep_freed_memory", "register_pde"]
