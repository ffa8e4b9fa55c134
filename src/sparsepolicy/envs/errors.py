"""What can be wrong with a PDE, as errors that say so: a definition the pipeline cannot run
(a factory that fails, arrays of the wrong shape, non-finite values) and a state that blows up
before any action could control it. Both are ``ValueError``: bad input, which the command line
reports as a message and exit code 2, never as a traceback."""

from __future__ import annotations

__all__ = ["PDEBlowUp", "PDECheckError", "PDEDefinitionError"]


class PDEDefinitionError(ValueError):
    """A PDE cannot be built or supplies something the pipeline cannot use (named)."""


class PDECheckError(PDEDefinitionError):
    """A PDE failed :func:`sparsepolicy.envs.check_pde`; the message lists every failed check."""


class PDEBlowUp(ValueError):
    """The PDE's state left its ``blowup_bound`` before control began: in the uncontrolled
    warm-up, where no policy can be blamed (the message names the parameter, the step and the
    bound)."""
