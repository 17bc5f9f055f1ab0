"""Bad input gets a clear error and loses nothing."""

import io
import json
import pickle
import zipfile

import gymnasium as gym
import numpy as np
import pytest

import envs  # noqa: F401
from gps_agents import ILQG
from gps_agents.known_model.ilqr import ILQROptions, ilqr
from gps_agents.known_model.model import AnalyticModel, ModelError
from gps_agents.save_util import UnsafeOrCorruptFileError


def test_discrete_action_env_is_refused_with_a_clear_message():
    with pytest.raises(TypeError, match=r"Box.*Discrete|Discrete.*Box"):
        ILQG(env=gym.make("CartPole-v1"))


def test_env_without_a_model_names_what_is_missing():
    # Gymnasium's pendulum has a Box action space but no known-model protocol
    with pytest.raises(TypeError) as err:
        ILQG(env=gym.make("Pendulum-v1"))
    message = str(err.value)
    for missing in ("dynamics", "dynamics_derivatives", "cost", "initial_state"):
        assert missing in message


@pytest.mark.parametrize("kwargs, match", [
    ({"method": "newton"}, "ilqr"),
    ({"mpc_replan_every": 0}, "mpc_replan_every"),
    ({"num_samples": 0}, "num_samples"),
    ({"max_iter": 0}, "max_iter"),
])
def test_bad_arguments_say_what_is_wrong(kwargs, match):
    with pytest.raises(ValueError, match=match):
        ILQG(env=gym.make("gps/Pendulum-v0"), **kwargs)


@pytest.fixture
def saved(tmp_path):
    agent = ILQG(env=gym.make("gps/DoubleIntegrator-v0"), max_iter=20, seed=0)
    agent.learn(800)
    path = tmp_path / "agent.zip"
    agent.save(path)
    return agent, path


def test_corrupt_files_are_refused_and_the_original_is_untouched(saved, tmp_path):
    _, path = saved
    original = path.read_bytes()
    garbage = tmp_path / "garbage.zip"
    garbage.write_bytes(b"definitely not a zip" * 10)
    truncated = tmp_path / "truncated.zip"
    truncated.write_bytes(original[: len(original) // 2])
    for bad in (garbage, truncated):
        with pytest.raises(UnsafeOrCorruptFileError):
            ILQG.load(bad)
    with pytest.raises(FileNotFoundError):
        ILQG.load(tmp_path / "missing.zip")
    assert path.read_bytes() == original
    ILQG.load(path)


def test_wrong_class_and_foreign_archives_are_refused(saved, tmp_path):
    _, path = saved
    other = tmp_path / "other.zip"
    with zipfile.ZipFile(path) as src, zipfile.ZipFile(other, "w") as dst:
        meta = json.loads(src.read("meta.json"))
        meta["class"] = "PPO"
        dst.writestr("meta.json", json.dumps(meta))
        dst.writestr("arrays.npz", src.read("arrays.npz"))
    with pytest.raises(UnsafeOrCorruptFileError, match="PPO"):
        ILQG.load(other)
    sb3_like = tmp_path / "sb3.zip"
    with zipfile.ZipFile(sb3_like, "w") as dst:
        dst.writestr("data", "{}")
        dst.writestr("policy.pth", b"")
    with pytest.raises(UnsafeOrCorruptFileError, match="pickled"):
        ILQG.load(sb3_like)


class Payload:
    """Unpickling this runs code: it writes a marker file."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, "w"))


def test_crafted_file_whose_unpickling_would_run_code_is_refused(saved, tmp_path):
    _, path = saved
    marker = tmp_path / "pwned"
    crafted = tmp_path / "crafted.zip"
    payload = np.empty(1, dtype=object)
    payload[0] = Payload(marker)
    buffer = io.BytesIO()
    np.save(buffer, payload, allow_pickle=True)
    npz = io.BytesIO()
    with zipfile.ZipFile(path) as src, zipfile.ZipFile(npz, "w") as arrays:
        with zipfile.ZipFile(io.BytesIO(src.read("arrays.npz"))) as good:
            for name in good.namelist():
                if name != "policy/K.npy":
                    arrays.writestr(name, good.read(name))
        arrays.writestr("policy/K.npy", buffer.getvalue())  # replaces a real array with the payload
        meta = src.read("meta.json")
    with zipfile.ZipFile(crafted, "w") as dst:
        dst.writestr("meta.json", meta)
        dst.writestr("arrays.npz", npz.getvalue())
    # sanity: the payload really would run when unpickled
    pickle.loads(pickle.dumps(Payload(tmp_path / "control")))
    assert (tmp_path / "control").exists()
    with pytest.raises(UnsafeOrCorruptFileError, match="pickled objects"):
        ILQG.load(crafted)
    assert not marker.exists()


class NaNBeyond(AnalyticModel):
    """A pendulum model that returns NaN (dynamics) whenever |u| exceeds a threshold."""

    def __init__(self, threshold):
        super().__init__(gym.make("gps/Pendulum-v0", max_torque=None).unwrapped)
        self.threshold = threshold
        self.jit_step = None  # use the vectorised (NaN-producing) dynamics

    def step(self, X, U):
        out = super().step(X, U)
        out[np.abs(U[..., 0]) > self.threshold] = np.nan
        return out


def test_nan_from_the_model_is_rejected_by_the_line_search():
    model = NaNBeyond(threshold=7.0)
    x0 = model.set_condition(0)
    res = ilqr(model, x0, np.zeros((100, 1)), ILQROptions(max_iter=100))
    assert np.all(np.isfinite(res.U)) and np.all(np.isfinite(res.X)) and np.all(np.isfinite(res.K))
    assert np.abs(res.U).max() <= 7.0 + 1e-9
    assert np.isfinite(res.cost) and res.cost < res.cost_history[0]


def test_nan_derivatives_raise_a_model_error():
    model = AnalyticModel(gym.make("gps/Pendulum-v0").unwrapped)
    model.derivatives = lambda X, U: (np.full((len(X), 2, 2), np.nan), np.zeros((len(X), 2, 1)))
    with pytest.raises(ModelError, match="non-finite dynamics Jacobians at step 0"):
        ilqr(model, model.set_condition(0), np.zeros((100, 1)))


def test_inf_cost_at_the_start_raises():
    model = AnalyticModel(gym.make("gps/Pendulum-v0").unwrapped)
    model.cost_value = lambda X, U: np.full(X.shape[:2], np.inf)
    with pytest.raises(ModelError, match="non-finite cost"):
        ilqr(model, model.set_condition(0), np.zeros((100, 1)))


def test_observation_that_is_not_the_state_is_refused_for_tvlg_agents():
    class Blind(gym.ObservationWrapper):
        def __init__(self, env):
            super().__init__(env)
            self.observation_space = gym.spaces.Box(-np.inf, np.inf, (1,), np.float64)

        def observation(self, obs):
            return obs[:1]

    with pytest.raises(ValueError, match="state"):
        ILQG(env=Blind(gym.make("gps/Pendulum-v0")))
