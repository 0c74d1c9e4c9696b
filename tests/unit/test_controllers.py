"""Controllers: the API's declarations and checks, and the built-ins' limits, anti-windup,
bumpless start and telemetry."""

from __future__ import annotations

import numpy as np
import pytest

from lab.core.control import (
    KERNEL,
    Controller,
    KernelController,
    Parameter,
    Term,
    configure,
    declared,
    kernel,
)
from lab.core.fuzzy_neural import FuzzyNeural
from lab.errors import PluginError
from lab.plugins import available

DT = 1e-3
BUILTINS = ("pid", "fpid", "fn")


@pytest.fixture(params=BUILTINS)
def cls(request: pytest.FixtureRequest) -> type[Controller]:
    return available()[request.param].cls


def test_the_built_ins_are_found_by_their_entry_points() -> None:
    assert set(BUILTINS) <= set(available())
    for name in BUILTINS:
        found = available()[name]
        assert found.origin.startswith("built-in") and found.name == name
        assert issubclass(found.cls, KernelController)


def test_zero_error_gives_zero_output(cls: type[Controller]) -> None:
    c = cls()
    for _ in range(100):
        duty = c.step(np.array([5.0, 10.0]), np.array([5.0, 10.0]), DT)
    assert np.all(duty == 0.0)


def test_output_sign_follows_error(cls: type[Controller]) -> None:
    c = cls()
    for _ in range(2):  # the first step after a reset holds the start output
        duty = c.step(np.zeros(2), np.array([1.0, -1.0]), DT)
    assert duty[0] > 0 > duty[1]


def test_output_stays_within_limits(cls: type[Controller]) -> None:
    c = cls()
    rng = np.random.default_rng(1)
    for _ in range(2000):
        duty = c.step(rng.normal(0, 30, 2), rng.normal(0, 30, 2), DT)
        assert np.all(np.abs(duty) <= 1.0)


def _samples_to_reverse(cls: type[Controller], saturated_s: float) -> int:
    c = cls()
    for _ in range(int(saturated_s / DT)):
        duty = c.step(np.zeros(2), np.full(2, 20.0), DT)
    np.testing.assert_allclose(duty, 1.0)
    for k in range(5000):
        if np.all(c.step(np.zeros(2), np.full(2, -5.0), DT) < 0):
            return k + 1
    raise AssertionError("the output never reversed")


def test_anti_windup(cls: type[Controller]) -> None:
    """Saturating for 10 s winds nothing up: the output reverses as fast as after 3 s."""
    short, long = _samples_to_reverse(cls, 3.0), _samples_to_reverse(cls, 10.0)
    assert long <= short + 1
    assert short < 1000


@pytest.mark.parametrize("start", [-0.4, 0.0, 0.7])
def test_reset_starts_from_the_given_output(cls: type[Controller], start: float) -> None:
    """The first step after reset(duty0) outputs duty0: a runtime switch is bumpless."""
    c = cls()
    for _ in range(300):
        c.step(np.zeros(2), np.array([3.0, -2.0]), DT)
    c.reset(np.array([start, -start]))
    duty = c.step(np.array([0.5, 1.0]), np.array([0.0, 1.7]), DT)
    # PID adds its integral increment Kp T/Ti e of the first sample: under 1e-3 of full scale.
    tol = 1e-3 if cls.name == "pid" else 1e-12
    np.testing.assert_allclose(duty, [start, -start], atol=tol)


def test_terms_describe_the_output(cls: type[Controller]) -> None:
    c = cls()
    for _ in range(2):
        duty = c.step(np.zeros(2), np.array([0.5, 0.2]), DT)
    at = {t.name: i for i, t in enumerate(cls.telemetry)}
    terms = c.terms
    np.testing.assert_allclose(terms[:, at["u"]], duty * c.params["u_max_v"])
    parts = sum(terms[:, at[n]] for n in ("p", "i", "d") if n in at)
    np.testing.assert_allclose(parts, terms[:, at["u"]], atol=1e-12)


def test_fn_weights_learn_and_stay_bounded() -> None:
    c = FuzzyNeural()
    w0 = np.array([c.params[f"w0_{i}"] for i in (1, 2, 3)])
    for _ in range(3000):
        c.step(np.zeros(2), np.array([1.5, -1.5]), DT)
    w = c.terms[:, 4:7]
    assert [t.name for t in FuzzyNeural.telemetry[4:7]] == ["w1", "w2", "w3"]
    assert not np.allclose(w, w0)
    assert np.all((w >= c.params["w_min"]) & (w <= c.params["w_max"]))


def test_fn_literal_form_is_selectable() -> None:
    rec, lit = FuzzyNeural(), FuzzyNeural({"form": "literal"})
    ref = np.array([1.0, 1.0])
    for _ in range(200):
        a, b = rec.step(np.zeros(2), ref, DT), lit.step(np.zeros(2), ref, DT)
    assert not np.allclose(a, b)
    dw = lit.terms[0, 4:7] - np.array([lit.params[f"w0_{i}"] for i in (1, 2, 3)])
    np.testing.assert_allclose(dw, dw[0])  # the literal reading moves all three weights alike
    assert dw[0] != 0


def test_dt_must_be_positive(cls: type[Controller]) -> None:
    with pytest.raises(ValueError, match="dt must be > 0"):
        cls().step(np.zeros(2), np.zeros(2), 0.0)


@pytest.mark.parametrize(
    ("name", "table", "message"),
    [
        ("pid", {"kp_v_per_deg": 0.0}, "kp_v_per_deg must be non-zero"),
        ("pid", {"kp": 2.0}, r"kp: unknown parameter \(known: u_max_v, kp_v_per_deg"),
        ("pid", {"ti_s": -1.0}, r"ti_s = -1 is outside \[0.001, 1000\]"),
        ("fpid", {"alpha": "big"}, "alpha: expected a number, got 'big'"),
        ("fn", {"w_min": 8.0, "w_max": 6.0}, r"w_min \(8.0\) must be <= w_max \(6.0\)"),
        ("fn", {"form": "other"}, "form: 'other' is not one of 'recommended', 'literal'"),
        ("fn", {"derivative_channel": 1}, "derivative_channel: expected true or false"),
    ],
)
def test_parameter_checks(name: str, table: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        configure(available()[name].cls, table)


class _Good(Controller):
    name = "good"
    parameters = (Parameter("k", "1/deg", 1.0, (0.0, 2.0), True),)
    telemetry = (Term("e", "deg"),)

    def reset(self, duty0: np.ndarray) -> None:
        pass

    def step(self, measured_deg: np.ndarray, reference_deg: np.ndarray, dt: float) -> np.ndarray:
        return np.zeros(2)


def _variant(**attrs: object) -> type:
    return type("Variant", (_Good,), attrs)


@pytest.mark.parametrize(
    ("cls", "message"),
    [
        (object, "not a subclass of lab.Controller"),
        (_variant(name="Bad Name"), "is not lowercase"),
        (
            type("NoStep", (Controller,), {"name": "x", "reset": _Good.reset}),
            "does not define step",
        ),
        (_variant(parameters=(Parameter("k", default=3.0, bounds=(0.0, 2.0)),)), "outside"),
        (_variant(parameters=(Parameter("k", bounds=(2.0, 1.0)),)), "low > high"),
        (_variant(parameters=(Parameter("k", "", 1.0, (0.0, 2.0), (0.5, 5.0)),)), "tuned within"),
        (_variant(parameters=(Parameter("k", tune=True),)), "not finite"),
        (_variant(telemetry=(Term("sample"),)), "free name"),
        (_variant(telemetry=(Term("k"),)), "declared twice"),
        (type("K", (KernelController,), {**vars(_Good), "kernel": None}), "@lab.kernel"),
    ],
)
def test_a_declaration_that_cannot_hold_is_refused(cls: type, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        declared(cls)
    declared(_Good)


def _kernel_class(step: object) -> type[KernelController]:
    def reset(self: KernelController, duty0: np.ndarray) -> None:
        self.state[:] = 0.0

    return type("Lazy", (KernelController,), {"name": "lazy", "kernel": step, "reset": reset})


@kernel
def _difference(p, s, measured_deg, reference_deg, dt, duty, terms):
    for j in range(2):
        duty[j] = 0.1 * (reference_deg[j] - measured_deg[j])


@kernel
def _untypable(p, s, measured_deg, reference_deg, dt, duty, terms):
    duty[0] = "one" + p[0]


def test_a_kernel_compiles_for_its_one_signature_when_its_first_controller_is_made() -> None:
    cls = _kernel_class(_difference)
    declared(cls)  # usable as declared, before anything compiles
    assert _difference.signatures == []
    c = cls()
    assert [tuple(s) for s in _difference.signatures] == [KERNEL.args]
    np.testing.assert_array_equal(c.step(np.zeros(2), np.array([1.0, -2.0]), DT), [0.1, -0.2])
    with pytest.raises(TypeError):  # another signature is refused, not compiled
        _difference(c.p, c.state, np.zeros(2, np.int64), np.zeros(2), DT, c.duty, c.terms)


def test_a_kernel_that_does_not_compile_is_one_plugin_error_naming_its_class() -> None:
    cls = _kernel_class(_untypable)
    declared(cls)
    with pytest.raises(PluginError, match=r"^Lazy\.kernel does not compile: TypingError: "):
        cls()
