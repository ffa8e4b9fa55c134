"""Sparse dictionary policies (libraries, gates, actors, equations).

The paper's policy ``a = tanh(Theta(s) (Xi . Z))`` (Botteghi & Fasel, eq. 13) in parts:

- ``libraries``: feature maps ``Theta`` (polynomial, Fourier, concatenations) in torch and sympy;
- ``gates``: hard-concrete L0 gates;
- ``dictionary``: the shared linear-in-features model ``Theta(s) (Xi . Z)``;
- ``actors``: ``SparsePolynomialActor``, ``LocalPolynomialActor`` (``local``: one law shared by
  every actuator) and ``MLPActor`` behind one registry (``make_actor``);
- ``normalization``: frozen input standardisation saved with a network;
- ``pruning``: term contributions, budgets, and fixing a model's support (``prune``);
- ``cards``: law cards, each term's contribution and kind (feedback, feed-forward, mixed);
- ``equations``: learned laws as sympy data, text, LaTeX and numpy callables;
- ``regression``: ``SparsePolynomialRegressor``, the sklearn-style supervised front end;
- ``distill``: ``distill_policy``, post-hoc fitting of a sparse law to a trained policy's actions
  (the SINDy-RL baseline; STLSQ needs the ``distill`` extra);
- ``io``: saving and loading as JSON config plus safetensors.
"""

from sparsepolicy.policies.actors import ACTORS, MLPActor, SparsePolynomialActor, make_actor
from sparsepolicy.policies.dictionary import (
    SPARSITIES,
    ActiveTerms,
    DictionaryActor,
    SparseDictionary,
)
from sparsepolicy.policies.distill import DistillationReport, distill_policy
from sparsepolicy.policies.equations import Equations, Law, Term, build_equations
from sparsepolicy.policies.gates import LOG_ALPHA_BOUNDS, HardConcreteGate
from sparsepolicy.policies.io import load_actor, load_regressor, save_actor, save_regressor
from sparsepolicy.policies.libraries import (
    LIBRARIES,
    ConcatLibrary,
    FourierLibrary,
    Library,
    PolynomialLibrary,
    library_from_config,
    observation_library,
    observation_library_size,
)
from sparsepolicy.policies.local import LocalEquations, LocalPolynomialActor, local_inputs_matrix
from sparsepolicy.policies.normalization import InputNormalizer
from sparsepolicy.policies.pruning import (
    BUDGET_SCOPES,
    budget_mask,
    greedy_mask,
    prune,
    term_contributions,
)
from sparsepolicy.policies.regression import SparsePolynomialRegressor

__all__ = [
    "ACTORS",
    "BUDGET_SCOPES",
    "LIBRARIES",
    "LOG_ALPHA_BOUNDS",
    "SPARSITIES",
    "ActiveTerms",
    "ConcatLibrary",
    "DictionaryActor",
    "DistillationReport",
    "Equations",
    "FourierLibrary",
    "HardConcreteGate",
    "InputNormalizer",
    "Law",
    "Library",
    "LocalEquations",
    "LocalPolynomialActor",
    "MLPActor",
    "PolynomialLibrary",
    "SparseDictionary",
    "SparsePolynomialActor",
    "SparsePolynomialRegressor",
    "Term",
    "budget_mask",
    "build_equations",
    "distill_policy",
    "greedy_mask",
    "library_from_config",
    "load_actor",
    "load_regressor",
    "local_inputs_matrix",
    "make_actor",
    "observation_library",
    "observation_library_size",
    "prune",
    "save_actor",
    "save_regressor",
    "term_contributions",
]
