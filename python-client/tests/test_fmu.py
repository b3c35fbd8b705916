"""The FMUs of `halfcar-env export-fmu` (the plant) and `halfcar-train export-fmu` (controllers),
checked with FMPy, a tool no one here wrote: its validator, and its FMI 2.0 Co-Simulation
wrapper driving the FMUs against what the Rust binaries compute.

Tolerances: the controller FMU computes its actions from the same float32 observations as the
env, so actions and forces are compared bit for bit. The plant FMU gets the road at each
communication point and its rate as an input derivative ((q1 - q0)/dt, one rounding in Python),
so its road differs from the env's by an ulp: states and J are compared to 1e-9 of each channel's
range (the issue's bound; measured ~1e-14).
"""

from __future__ import annotations

import csv
import json
import subprocess
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave, defaultCallbacks, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE
from fmpy.validation import validate_fmu

from halfcar_gym import find_binary
from halfcar_gym._server import find_train_binary

# short episodes keep the debug builds quick: 2 s with 0.5 s of warm-up, 1 ms steps
# The FMUs compute in f64, the reference precision of the tools that import them; the Rust runs
# they are compared with bit for bit run the f64 kernel (the env's default is f32).
F64 = ["--set", 'sim.precision="f64"']
SETS = ["--set", "sim.duration=2", "--set", "sim.warmup=0.5", *F64]
RUN = ["--generations", "3", "--population", "8", "--roads", "4", "--train-duration", "1.0"]
ROUGH = """
[vehicle]
tyre_contact = "unilateral"
[road]
source = "flat"
speed = 10.0
[[road.events]]
kind = "bump"
at = 0.5
height = 0.15
length = 0.6
[sim]
duration = 2.0
warmup = 0.5
"""


def run(*args: str, timeout: float = 600) -> subprocess.CompletedProcess[str]:
    return subprocess.run(list(args), check=True, capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def bins() -> tuple[str, str]:
    t = find_train_binary()
    if t is None:
        pytest.skip("halfcar-train is not built (cargo build -p halfcar-trainer)")
    return find_binary(), t


@pytest.fixture(scope="module")
def work(tmp_path_factory: pytest.TempPathFactory, bins: tuple[str, str]) -> Path:
    d = tmp_path_factory.mktemp("fmu")
    env, train = bins
    run(train, "train", *RUN, *SETS, "--out", str(d / "run"), "-q", "--no-report")
    (d / "rough.toml").write_text(ROUGH)
    run(env, "export-fmu", *SETS, "--out", str(d / "plant.fmu"))
    run(env, "export-fmu", "--config", str(d / "rough.toml"), "--out", str(d / "plant_rough.fmu"))
    run(env, "export-fmu", *SETS, "--set", 'control.mode="semi_active"', "--out", str(d / "plant_semi.fmu"))
    return d


POLICIES = {
    "trained": None,  # the GA run's policy.bin (sensors, active)
    "lqr": "lqr",  # full state, active
    "skyhook": "skyhook@semi_active",  # sensors, semi-active
    "clipped": "clipped-lqr",  # full state, semi-active
}


def policy_spec(work: Path, key: str) -> str:
    return POLICIES[key] or str(work / "run" / "policy.bin")


def controller(work: Path, bins: tuple[str, str], key: str) -> Path:
    out = work / f"controller_{key}.fmu"
    if not out.exists():
        run(bins[1], "export-fmu", "--policy", policy_spec(work, key), *SETS, "--out", str(out))
    return out


class Slave:
    """An FMU instantiated by FMPy, with its variables by name and the messages it logged."""

    def __init__(self, path: Path, name: str = "x") -> None:
        self.md = read_model_description(str(path))
        self.dir = extract(str(path))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.messages: list[tuple[int, str]] = []

        def log(_env, _inst, status, _cat, message):  # noqa: ANN001
            self.messages.append((status, message.decode()))

        self._logger = fmi2CallbackLoggerTYPE(log)
        self.callbacks = fmi2CallbackFunctions()
        self.callbacks.logger = self._logger
        self.callbacks.allocateMemory = defaultCallbacks.allocateMemory
        self.callbacks.freeMemory = defaultCallbacks.freeMemory
        self.fmu = FMU2Slave(
            guid=self.md.guid,
            unzipDirectory=self.dir,
            modelIdentifier=self.md.coSimulation.modelIdentifier,
            instanceName=name,
        )
        self.fmu.instantiate(callbacks=self.callbacks)

    def start(self, **values: float) -> None:
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()
        self.set(**values)
        self.fmu.exitInitializationMode()

    def set(self, **values: float) -> None:
        if values:
            self.fmu.setReal([self.vr[k] for k in values], list(values.values()))

    def get(self, names: list[str]) -> list[float]:
        return self.fmu.getReal([self.vr[n] for n in names])

    def names(self, causality: str) -> list[str]:
        return [v.name for v in self.md.modelVariables if v.causality == causality]

    def close(self) -> None:
        self.fmu.terminate()
        self.fmu.freeInstance()


def read_csv(path: Path) -> dict[str, np.ndarray]:
    with open(path) as f:
        rows = list(csv.reader(f))
    head, data = rows[0], np.array(rows[1:], dtype=np.float64)
    return {h: data[:, i] for i, h in enumerate(head)}


def column(t: dict[str, np.ndarray], prefix: str) -> np.ndarray:
    (k,) = [k for k in t if k.split("[")[0] == prefix]
    return t[k]


# --------------------------------------------------------------------------- validation


def test_fmpy_finds_nothing_wrong_in_any_fmu(work: Path, bins: tuple[str, str]) -> None:
    fmus = [work / "plant.fmu", work / "plant_rough.fmu", work / "plant_semi.fmu"]
    fmus += [controller(work, bins, k) for k in POLICIES]
    for f in fmus:
        assert validate_fmu(str(f)) == [], f.name
        md = read_model_description(str(f))
        assert md.fmiVersion == "2.0" and md.coSimulation is not None
        for v in md.modelVariables:
            assert v.description, (f.name, v.name)
    plant = read_model_description(str(work / "plant.fmu"))
    names = {v.name: v for v in plant.modelVariables}
    assert names["road_front"].causality == "input" and names["force_front"].unit == "N"
    assert names["vehicle.body_mass"].causality == "parameter" and float(names["vehicle.body_mass"].start) == 690.0
    assert float(plant.defaultExperiment.stepSize) == 0.001


# --------------------------------------------------------------------------- controller


@pytest.mark.parametrize("key", list(POLICIES))
def test_controller_fmu_on_report_traces_gives_the_rust_actions_bit_for_bit(
    work: Path, bins: tuple[str, str], key: str
) -> None:
    rep = work / f"report_{key}"
    spec = policy_spec(work, key)
    run(bins[1], "report", "--policy", spec, *SETS, "--cars", "2", "--trace-cars", "1", "--out", str(rep), "-q")
    t = read_csv(rep / "traces.csv")
    s = Slave(controller(work, bins, key))
    s.start()
    inputs = s.names("input")
    outputs = s.names("output")
    semi = "damping_front" in outputs
    assert inputs and all(any(k.split("[")[0] == f"policy_obs_{n}" for k in t) for n in inputs)
    steps = len(t["t"])
    got = np.zeros((steps, len(outputs)))
    for k in range(steps):
        s.set(**{n: float(column(t, f"policy_obs_{n}")[k]) for n in inputs})
        got[k] = s.get(outputs)
        s.fmu.doStep(currentCommunicationPoint=k * 0.001, communicationStepSize=0.001)
    s.close()
    out = {n: got[:, i] for i, n in enumerate(outputs)}
    for side in ("front", "rear"):
        want = column(t, f"policy_action_{side}")
        assert np.array_equal(out[f"action_{side}"], want), side
        if semi:
            c = 1058.0 + 0.5 * (np.clip(want, -1, 1) + 1.0) * (1937.0 - 1058.0)
            np.testing.assert_allclose(out[f"damping_{side}"], c, rtol=1e-15)
            assert np.all((out[f"motor_angle_{side}"] >= -1e-6) & (out[f"motor_angle_{side}"] <= 45.91))
        else:
            assert np.array_equal(out[f"force_{side}"], column(t, f"policy_{side}_force")), side
    assert np.std(out["action_front"]) > 0, "the policy acted"


# --------------------------------------------------------------------------- plant


def drive_plant(s: Slave, tr: dict[str, np.ndarray], dt: float, **inputs: float) -> dict[str, np.ndarray]:
    """Drives the plant FMU on the road of a `simulate --trace` file; returns its outputs per row."""
    qf, qr = tr["q_f"], tr["q_r"]
    s.start(road_front=float(qf[0]), road_rear=float(qr[0]), **inputs)
    names = list(tr)[1:]
    rows = [s.get(names)]
    vf, vr = s.vr["road_front"], s.vr["road_rear"]
    for k in range(len(qf) - 1):
        s.set(road_front=float(qf[k]), road_rear=float(qr[k]))
        d = [(qf[k + 1] - qf[k]) / dt, (qr[k + 1] - qr[k]) / dt]
        s.fmu.setRealInputDerivatives([vf, vr], [1, 1], d)
        s.fmu.doStep(currentCommunicationPoint=k * dt, communicationStepSize=dt)
        rows.append(s.get(names))
    s.close()
    a = np.array(rows)
    return {n: a[:, i] for i, n in enumerate(names)}


@pytest.mark.parametrize("case", ["random", "rough"])
def test_plant_fmu_with_zero_force_reproduces_simulate(work: Path, bins: tuple[str, str], case: str) -> None:
    trace = work / f"sim_{case}.csv"
    cfg = ["--config", str(work / "rough.toml"), *F64] if case == "rough" else SETS
    run(bins[0], "simulate", *cfg, "--cars", "1", "--seed", "5", "--trace", str(trace), "--json")
    tr = read_csv(trace)
    fmu = work / ("plant_rough.fmu" if case == "rough" else "plant.fmu")
    got = drive_plant(Slave(fmu), tr, 0.001, force_front=0.0, force_rear=0.0)
    for n in list(tr)[1:]:
        scale = max(np.max(np.abs(tr[n])), 1e-12)
        err = np.max(np.abs(got[n] - tr[n])) / scale
        assert err <= 1e-9, f"{n}: {err:.2e} of its range"
        print(f"{case} {n}: max error {err:.1e} of its range")
    if case == "rough":
        # the 15 cm bump at 10 m/s makes the wheels fly and the struts reach their stops: the
        # unilateral tyre and the bump stops are in the FMU
        travel = tr["z_b"] + 1.3 * tr["theta"] - tr["z_uf"]
        assert np.max(np.abs(travel)) > 0.08


def test_plant_parameters_change_the_car(work: Path) -> None:
    def body_acc_peak(**params: float) -> float:
        s = Slave(work / "plant.fmu")
        s.start(**params)
        peak = 0.0
        for k in range(300):
            s.set(road_front=0.01 if k > 10 else 0.0)
            s.fmu.doStep(currentCommunicationPoint=k * 0.001, communicationStepSize=0.001)
            peak = max(peak, abs(s.get(["body_acc"])[0]))
        s.close()
        return peak

    light, heavy = body_acc_peak(), body_acc_peak(**{"vehicle.body_mass": 1380.0})
    assert heavy < 0.8 * light, (light, heavy)


# --------------------------------------------------------------------------- closed loop


@pytest.mark.parametrize("key", ["trained", "skyhook"])
def test_plant_and_controller_in_a_loop_score_evaluates_j(work: Path, bins: tuple[str, str], key: str) -> None:
    env, train = bins
    spec = policy_spec(work, key)
    semi = key == "skyhook"
    ev = json.loads(run(train, "evaluate", "--policy", spec, *SETS, "--cars", "1", "--seed", "11", "--json").stdout)
    # the road car 0 of seed 11 meets (it does not depend on the car)
    trace = work / f"road_{key}.csv"
    run(env, "simulate", *SETS, "--cars", "1", "--seed", "11", "--trace", str(trace))
    tr = read_csv(trace)
    qf, qr = tr["q_f"], tr["q_r"]
    plant = Slave(work / ("plant_semi.fmu" if semi else "plant.fmu"), "plant")
    ctrl = Slave(controller(work, bins, key), "controller")
    obs = ctrl.names("input")
    cmd = ["damping_front", "damping_rear"] if semi else ["force_front", "force_rear"]
    plant.start(road_front=float(qf[0]), road_rear=float(qr[0]))
    ctrl.start()
    dt, warmup = 0.001, 500
    total, count = 0.0, 0
    for k in range(len(qf) - 1):
        ctrl.set(**dict(zip(obs, plant.get(obs))))
        plant.set(**dict(zip(cmd, ctrl.get(cmd))), road_front=float(qf[k]), road_rear=float(qr[k]))
        d = [(qf[k + 1] - qf[k]) / dt, (qr[k + 1] - qr[k]) / dt]
        plant.fmu.setRealInputDerivatives([plant.vr["road_front"], plant.vr["road_rear"]], [1, 1], d)
        plant.fmu.doStep(currentCommunicationPoint=k * dt, communicationStepSize=dt)
        ctrl.fmu.doStep(currentCommunicationPoint=k * dt, communicationStepSize=dt)
        if k + 1 > warmup:
            total += plant.get(["J"])[0]
            count += 1
    plant.close()
    ctrl.close()
    j = total / count
    print(f"{key}: J from the FMUs {j!r}, evaluate {ev['J']!r}")
    assert abs(j - ev["J"]) <= 1e-9 * ev["J"], (j, ev["J"])


# --------------------------------------------------------------------------- bad input


def test_export_refuses_what_an_fmu_cannot_carry(bins: tuple[str, str], tmp_path: Path) -> None:
    _, train = bins
    cases = [
        (["--policy", "preview-lqr", "--set", 'road.rear="delayed"'], "road preview"),
        (["--policy", "passive"], "passive"),
        (["--policy", str(tmp_path / "nope.bin")], "unknown policy"),
    ]
    junk = tmp_path / "junk.bin"
    junk.write_bytes(b"not a policy")
    cases.append((["--policy", str(junk)], "is not a halfcar policy file"))
    for args, words in cases:
        p = subprocess.run([train, "export-fmu", *args, "--out", str(tmp_path / "x.fmu")], capture_output=True, text=True)
        assert p.returncode == 1, (args, p.stdout)
        assert words in p.stderr and len(p.stderr.strip().splitlines()) == 1, p.stderr
        assert not (tmp_path / "x.fmu").exists()


def test_calls_out_of_order_and_bad_inputs_are_errors_with_messages(work: Path) -> None:
    # each error leaves the instance in FMI's error state; fmi2Reset brings it back
    s = Slave(work / "plant.fmu")
    with pytest.raises(FMICallException):
        s.fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=0.001)
    assert "fmi2DoStep called in state instantiated" in s.messages[-1][1]
    with pytest.raises(FMICallException):
        s.fmu.enterInitializationMode()
    assert "state error" in s.messages[-1][1]
    for bad, words in [
        (lambda: s.set(**{"vehicle.body_mass": 700.0}), "fixed parameter vehicle.body_mass only before"),
        (lambda: s.fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=0.0015), "whole number"),
        (lambda: s.fmu.doStep(currentCommunicationPoint=0.5, communicationStepSize=0.001), "does not continue"),
        (lambda: (s.set(force_front=float("nan")), s.fmu.doStep(0.0, 0.001)), "force_front = NaN is out of range"),
        (lambda: s.set(J=1.0), "J (vr"),
        (lambda: s.fmu.setRealInputDerivatives([s.vr["force_front"]], [1], [1.0]), "only road_front and road_rear"),
    ]:
        s.fmu.reset()
        s.start()
        with pytest.raises(FMICallException):
            bad()
        assert words in s.messages[-1][1], s.messages[-1]
        assert s.messages[-1][0] == 3  # fmi2Error
    s.fmu.reset()
    s.start()
    s.fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=0.001)
    s.close()

    s = Slave(work / "plant.fmu")
    s.fmu.setupExperiment(startTime=0.0)
    s.fmu.enterInitializationMode()
    s.set(**{"vehicle.body_mass": -1.0})
    with pytest.raises(FMICallException):
        s.fmu.exitInitializationMode()
    assert "vehicle.body_mass" in s.messages[-1][1] and "out of range" in s.messages[-1][1]
    s.fmu.freeInstance()

    # a GUID that is not the FMU's: instantiation fails with a message, no crash
    md = read_model_description(str(work / "plant.fmu"))
    bad = FMU2Slave(guid="{00000000-0000-0000-0000-000000000000}", unzipDirectory=extract(str(work / "plant.fmu")),
                    modelIdentifier=md.coSimulation.modelIdentifier)
    with pytest.raises(Exception, match="instantiate"):
        bad.instantiate()
