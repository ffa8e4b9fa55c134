"""Hand-written local layouts for the policies tests (no environment needed)."""


def ring_layout(n_actuators: int, n_parameters: int = 1) -> dict:
    """``LocalPolynomialActor`` layout arguments for ``n_actuators`` collocated sensors on a
    ring (window: left, own, right) and the parameters as they are, written by hand so the
    policies tests need no environment."""
    n = n_actuators
    return {
        "sensor_windows": [[(i - 1) % n, i, (i + 1) % n] for i in range(n)],
        "window_names": ["mL1", "m0", "mR1"],
        "parameter_columns": list(range(n, n + n_parameters)),
        "parameter_weights": [
            [[float(k == p) for p in range(n_parameters)] for k in range(n_parameters)]
            for _ in range(n)
        ],
        "parameter_names": [f"p{k + 1}" for k in range(n_parameters)],
    }
