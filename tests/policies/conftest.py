"""Shared set-up for the policies tests."""

from sparsepolicy._threads import set_threads

# Oversubscribed torch threads make these small ops ~10x slower on the shared 2-core machines.
set_threads(1)
