"""The pipeline on the 2-D PDEs: a law per actuator on a lattice is refused before anything is
built, its size is counted without building it, and the figures show 2-D fields."""

import itertools

import numpy as np
import pytest

from sparsepolicy.cli import main
from sparsepolicy.envs import pde_entry
from sparsepolicy.experiments import figures
from sparsepolicy.experiments.build import MAX_DICTIONARY_COEFFICIENTS, build_actor
from sparsepolicy.experiments.config import preset
from sparsepolicy.policies import observation_library, observation_library_size


@pytest.mark.parametrize(
    ("n_inputs", "n_parameters", "degree", "parameter_degree"),
    list(itertools.product((1, 4, 9), (0, 1, 3), (0, 1, 3), (None, 0, 2))),
)
def test_the_library_size_is_counted_without_building_it(
    n_inputs, n_parameters, degree, parameter_degree
):
    if n_parameters > n_inputs:
        return
    names = [f"x{i}" for i in range(n_inputs)]
    library = observation_library(names, degree, n_parameters, parameter_degree)
    assert observation_library_size(n_inputs, degree, n_parameters, parameter_degree) == (
        library.n_features
    )


def test_a_law_per_actuator_on_an_8x8_lattice_is_refused_with_its_size(tmp_path, capsys):
    out = tmp_path / "run"
    argv = ["train", "--env", "ks2d-8x8", "--agent", "l0-poly-td3", "--preset", "smoke"]
    assert main([*argv, "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "50,116 terms x 64 actuators = 3,207,424 coefficients" in err
    assert "'l0-local-td3', one law shared by the actuators (220 terms)" in err
    assert not out.exists()
    # without --quiet too, and no progress display before the error
    assert main([*argv, "--out", str(out)]) == 2
    captured = capsys.readouterr()
    assert "3,207,424 coefficients" in captured.err and captured.out == ""
    # the same refusal where the Python API builds an actor; 4 x 4 is built
    with pytest.raises(ValueError, match="3,207,424 coefficients"):
        config = preset("smoke", "ks2d-8x8", agent="l0-poly-td3")
        build_actor(config, config.pde_entry.pde)
    config = preset("smoke", "ks2d", agent="l0-poly-td3")
    actor = build_actor(config, config.pde_entry.pde)
    assert actor.library.n_features * 16 <= MAX_DICTIONARY_COEFFICIENTS


def test_a_2d_pde_of_ones_own_without_a_window_gets_a_whole_shell():
    # the generic "auto" window (3, 1-D's) would split the shell of 4 nearest lattice sensors
    from sparsepolicy.envs import KuramotoSivashinsky2D, register_pde

    class Mine(KuramotoSivashinsky2D):
        auto = {}  # noqa: RUF012 - a PDE of one's own that says nothing

    register_pde("mine2d", Mine, replace=True)
    config = preset("smoke", "mine2d", agent="l0-local-td3")
    assert config.window == 5
    actor = build_actor(config, config.pde_entry.pde)
    assert len(actor.window_names) == 5


def test_the_2d_figures_show_the_uncontrolled_and_the_end_of_the_episode(tmp_path):
    entry = pde_entry("kolmogorov")
    paths = figures.space_time(None, entry, tmp_path / "snapshots", max_episode_steps=3)
    assert {p.suffix for p in paths} >= {".png", ".pdf"}
    rows = (tmp_path / "snapshots.csv").read_text().splitlines()
    assert rows[0] == "agent,mu,c1,alpha_c2" and len(rows) == 1 + 2  # two test points
    assert all(r.startswith("uncontrolled,") for r in rows[1:])
    c1 = np.array([float(r.split(",")[2]) for r in rows[1:]])
    assert np.all(c1 > 1.0)  # the departure from the laminar flow, uncontrolled


def test_the_states_share_one_colour_scale_and_each_actuation_row_its_own():
    y_small, y_large = np.array([0.5, -1.0]), np.array([2.0, -3.0])
    u_row, zeros = np.array([0.2, -0.1]), np.zeros(2)
    rows = [("y", [y_small, y_large]), ("y", [y_small]), ("u", [u_row]), ("u", [zeros])]
    assert figures.colour_limits(rows) == [3.0, 3.0, 0.2, 1.0]


def test_a_row_of_2d_snapshots_is_drawn_on_one_colour_scale_with_one_colour_bar(
    tmp_path, monkeypatch
):
    drawn = []
    monkeypatch.setattr(figures, "_save", lambda fig, path: drawn.append(fig) or [path])
    figures.space_time(None, pde_entry("kolmogorov"), tmp_path / "s", max_episode_steps=3)
    (fig,) = drawn
    images = [im for ax in fig.axes for im in ax.get_images()]
    assert len(images) == 2  # the uncontrolled state at the two test points
    assert images[0].get_clim() == images[1].get_clim()
    peak = max(float(np.max(np.abs(im.get_array()))) for im in images)
    assert images[0].get_clim() == (-peak, peak)
    assert len(fig.axes) == 2 + 1  # one colour bar for the row


def test_the_uncontrolled_state_sets_the_states_scale_where_it_is_shown():
    # a DNN that blows the state up saturates instead of washing every other panel out
    uncontrolled, blown_up = [np.array([4.0, -2.0])], [np.array([100.0, -50.0])]
    rows = [("y", uncontrolled), ("y", blown_up), ("u", [np.array([1.0])])]
    assert figures.colour_limits(rows, reference=uncontrolled) == [4.0, 4.0, 1.0]
