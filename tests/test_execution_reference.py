"""The robot's per-step reference (ReferenceField) at the edges: beyond the training range, with
no frame seen, with frames placed absurdly far away, and with its arguments checked.

Expected values come from the model's own full ``reproduce`` (a separate implementation of the
same equations over whole time grids) or are written out by hand.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from workbench.model import TPGMM
from workbench.model.field import ReferenceField
from workbench.session import Session


@pytest.fixture(scope="module")
def session() -> Session:
    # The overflow phase below (10^153.55) was found for the bundled set with K = 6: pinned.
    return Session(n_components=6)


def reproduce(
    session: Session, phases: np.ndarray, hidden: tuple[str, ...] = (), poses: dict | None = None,
    model=None,
):
    """The reproduction of ``model`` (default the session's) at ``phases`` with the ``hidden``
    frames never seen and the frames at ``poses`` (default: where they are)."""
    available = {name: np.zeros(len(phases), dtype=bool) for name in hidden}
    task = session.task.task_parameters(
        session.poses if poses is None else poses, phases, available=available,
        reference_yaws=session.demoset.reference_yaws(),
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the model warns about extrapolation; that is the point
        return (session.model if model is None else model).reproduce(phases, task)


def assert_field_is_the_reproduction(gmr: ReferenceField, rep, phases: np.ndarray, mask: np.ndarray) -> None:
    for n, phase in enumerate(phases):
        mean, log10 = gmr.evaluate(phase, mask)
        np.testing.assert_allclose(mean, rep.mean[n], atol=1e-10)
        assert log10 == pytest.approx(rep.log_precision[n] / math.log(10.0), abs=1e-8)


def beyond(session: Session) -> np.ndarray:
    t_min, t_max = session.task.time_range
    return np.array([t_min - 2.0, t_min - 0.5, t_min - 0.01, t_max + 0.01, t_max + 0.1, t_max + 2.0])


@pytest.mark.parametrize("hidden", [(), ("dust_1",), ("dust_pan", "dust_2")])
def test_beyond_the_training_range_the_confidence_falls_as_in_the_models_reproduction(
    session: Session, hidden: tuple[str, ...]
) -> None:
    assert (session.model.data_min_[0], session.model.data_max_[0]) == session.task.time_range
    mask = np.array([name not in hidden for name in session.frame_names])
    gmr = session.reference_field()
    assert_field_is_the_reproduction(gmr, reproduce(session, beyond(session), hidden), beyond(session), mask)
    # and it does fall: two seconds out, the gate is far below its value at the range's end
    t_max = session.task.time_range[1]
    assert gmr.evaluate(t_max + 2.0, mask)[1] < gmr.evaluate(t_max, mask)[1] - 50.0


def test_beyond_the_range_a_density_that_rises_there_does_not_raise_the_confidence(
    session: Session,
) -> None:
    """With the pan in the workspace's corner the frames' product puts a component's time mean
    past the range's end, so the data's density just beyond 10 s is *higher* than at 10 s; the
    precision is only ever lowered beyond the range, never raised (as in ``reproduce``)."""
    poses = {**session.poses, "dust_pan": (0.15, -0.6, 0.0)}
    mask = np.ones(4, dtype=bool)
    phases = beyond(session)
    assert_field_is_the_reproduction(
        session.reference_field(poses), reproduce(session, phases, poses=poses), phases, mask
    )


def test_a_model_without_a_known_input_range_never_lowers_the_confidence(session: Session) -> None:
    """A model read from an older file has its parameters but no training range: its
    reproduction extrapolates the GMR as it is, and so does the reference field."""
    bare = TPGMM(n_components=session.model.n_components, reg=session.model.reg)
    for name in ("priors_", "means_", "covariances_", "n_frames_", "n_features_"):
        setattr(bare, name, getattr(session.model, name))
    fitted = session.reference_field()
    gmr = ReferenceField(bare, fitted._A, fitted._b)
    mask = np.array([True, False, True, True])
    phases = np.concatenate([beyond(session), [0.0, 5.0, 10.0]])
    rep = reproduce(session, phases, ("dust_pan",), model=bare)
    assert_field_is_the_reproduction(gmr, rep, phases, mask)
    assert gmr.evaluate(12.0, mask)[1] > fitted.evaluate(12.0, mask)[1] + 50.0  # no fall here


def test_with_no_frame_seen_the_reference_is_undefined_and_the_confidence_minus_infinity(
    session: Session,
) -> None:
    mean, log10 = session.reference_field().evaluate(5.0, np.zeros(4, dtype=bool))
    assert mean.shape == (4,) and np.isnan(mean).all()
    assert log10 == -math.inf


def test_the_defaults_are_the_papers_components_fusion_and_covariance(session: Session) -> None:
    explicit = session.reference_field()  # the session's settings: components, paper
    assert session.settings["fusion"] == "components" and session.settings["covariance"] == "paper"
    A, b = explicit._A, explicit._b
    default = ReferenceField(session.model, A, b)
    mask = np.array([True, True, False, True])
    for phase in (0.0, 3.3, 10.0):
        np.testing.assert_array_equal(default.evaluate(phase, mask)[0], explicit.evaluate(phase, mask)[0])
        assert default.evaluate(phase, mask)[1] == explicit.evaluate(phase, mask)[1]


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"fusion": "product"}, "fusion must be one of ('components', 'frames'), got 'product'"),
        ({"covariance": "full"}, "covariance must be one of ('paper', 'moment'), got 'full'"),
    ],
)
def test_an_unknown_fusion_or_covariance_is_refused_by_name(
    session: Session, kwargs: dict, message: str
) -> None:
    gmr = session.reference_field()
    with pytest.raises(ValueError) as error:
        ReferenceField(session.model, gmr._A, gmr._b, **kwargs)
    assert str(error.value) == message


def test_a_frame_placed_absurdly_far_away_is_refused_with_advice_and_no_numpy_warning(
    session: Session,
) -> None:
    poses = dict(session.poses)
    poses["dust_1"] = (1e300, 0.0, 0.0)
    gmr = session.reference_field(poses)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # an overflow warning would escape as an exception here
        with pytest.raises(ValueError) as error:
            gmr.evaluate(5.0, np.ones(4, dtype=bool))
    assert str(error.value) == (
        "the reference is not finite: the frames are too far outside the range of the training "
        "data; move them closer to where they were demonstrated"
    )


def test_a_phase_so_far_out_that_the_precision_overflows_is_refused(session: Session) -> None:
    """At t = 10^153.55 the reference is still a finite number but ``log |Sigma^-1|`` is below
    -1.8e308: minus infinity in floating point. A confidence of -inf is "no frame seen"; here a
    frame is seen, so it is refused."""
    t = 10.0**153.55
    gmr = session.reference_field()
    with np.errstate(all="ignore"):
        mean, log_precision = gmr._components_gmr(t, np.ones(4, dtype=bool))
    assert np.isfinite(mean).all() and log_precision == -math.inf  # the case this test is about
    with pytest.raises(ValueError, match="the reference is not finite"):
        gmr.evaluate(t, np.ones(4, dtype=bool))


def test_the_fields_reproduction_over_phases_is_its_per_step_evaluation(session: Session) -> None:
    """``ReferenceField.reproduce`` (what the LQR plans with: the model's full reproduction with an
    availability per phase) against ``evaluate`` one phase at a time (the cached products)."""
    gmr = session.reference_field()
    phases = np.linspace(0.0, 10.0, 23)
    available = np.ones((23, 4), dtype=bool)
    available[5:12, 1] = False
    available[9:20, 2] = False
    rep = gmr.reproduce(phases, available)
    for n, phase in enumerate(phases):
        mean, log10 = gmr.evaluate(phase, available[n])
        np.testing.assert_allclose(rep.mean[n], mean, atol=1e-10)
        assert rep.log_precision[n] / math.log(10.0) == pytest.approx(log10, abs=1e-9)
    with pytest.raises(ValueError, match="no frame is seen at some phase"):
        gmr.reproduce(phases, np.zeros((23, 4), dtype=bool))
