"""FMI stop semantics (issue 18, item 4): a foreign FMU that ends the simulation, warns, fails.

* ``RcStopper`` (pythonfmu, built here): its ``doStep`` returns ``fmi2Discard`` for the step that would pass
  ``stop_at_s``, and pythonfmu then answers ``fmi2GetBooleanStatus(fmi2Terminated)`` with true and
  ``fmi2GetRealStatus(fmi2LastSuccessfulTime)`` with the step's start (FMI 2.0 §4.2.3). railcosim ends the run
  there as a finished run (``terminated`` in summary.json, exit 0), records its Integer and Boolean outputs and
  assesses what was computed; fmpy's own ``simulate_fmu`` ends at the same time; libcosim fails the step.
  ``fail_at_s`` makes it raise in ``do_step`` (pythonfmu: ``fmi2Fatal``), ``warn_at_s`` log a warning.
* ``rc_status`` (a C FMU compiled here: a Python slave cannot return ``fmi2Warning`` or ``fmi2Error``): its
  ``doStep`` returns the status ``status`` (1 warning, 3 error) from ``status_at_s`` on, with a logged message.
"""

from __future__ import annotations

import json
import subprocess
import sys
import uuid
import zipfile
from pathlib import Path

import numpy as np
import pytest

from railcosim.orchestrator.results import Results

pytestmark = pytest.mark.integration

ROOT = Path(__file__).resolve().parents[1]
H = 1.0e-3
STOP_AT_S = 0.05

STOPPER = '''
import ctypes
import sys

from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real
from pythonfmu.enums import Fmi2Status


class RcStopper(Fmi2Slave):
    """Ends the simulation at stop_at_s; x_out is the input x_in of the step's start, steps the steps taken,
    past_half whether t >= stop_at_s / 2 (t the end of the step taken)."""

    def __init__(self, **kwargs):
        # pythonfmu 0.7.0 releases a reference to this module's dict at every fmi2Instantiate that it never
        # took (see railcosim.fmus.base.SubsystemSlave): one reference per instance balances it
        ctypes.pythonapi.Py_IncRef(ctypes.py_object(vars(sys.modules[type(self).__module__])))
        super().__init__(**kwargs)
        self.stop_at_s, self.fail_at_s, self.warn_at_s = 0.05, -1.0, -1.0
        self.x_in, self.x_out, self.steps, self.past_half = 0.0, 0.0, 0, False
        par = dict(causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed)
        for name in ("stop_at_s", "fail_at_s", "warn_at_s"):
            self.register_variable(Real(name, **par))
        self.register_variable(Real("x_in", causality=Fmi2Causality.input, variability=Fmi2Variability.continuous,
                                    description="[m] a position"))
        self.register_variable(Real("x_out", causality=Fmi2Causality.output, variability=Fmi2Variability.continuous,
                                    description="[m] x_in of the step's start"))
        self.register_variable(Integer("steps", causality=Fmi2Causality.output, variability=Fmi2Variability.discrete))
        self.register_variable(Boolean("past_half", causality=Fmi2Causality.output,
                                       variability=Fmi2Variability.discrete))

    def do_step(self, current_time, step_size):
        end = current_time + step_size
        if end > self.stop_at_s + 1e-9 * step_size:
            self.log(f"end of the measured section at t = {current_time:g} s", Fmi2Status.discard)
            return False  # pythonfmu: fmi2Discard, terminateSimulation, last successful time = current_time
        if 0.0 <= self.fail_at_s <= current_time + 1e-12:
            raise RuntimeError(f"sensor lost at t = {current_time:g} s")
        if 0.0 <= self.warn_at_s <= current_time + 1e-12:
            self.log(f"sensor reading clipped at t = {current_time:g} s", Fmi2Status.warning)
        self.x_out = self.x_in
        self.steps += 1
        self.past_half = end >= 0.5 * self.stop_at_s - 1e-12
        return True
'''

STATUS_C = r'''
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef void* fmi2Component;
typedef void* fmi2ComponentEnvironment;
typedef void* fmi2FMUstate;
typedef unsigned int fmi2ValueReference;
typedef double fmi2Real;
typedef int fmi2Integer;
typedef int fmi2Boolean;
typedef char fmi2Char;
typedef const fmi2Char* fmi2String;
typedef char fmi2Byte;
typedef enum { fmi2OK, fmi2Warning, fmi2Discard, fmi2Error, fmi2Fatal, fmi2Pending } fmi2Status;
typedef enum { fmi2ModelExchange, fmi2CoSimulation } fmi2Type;
typedef enum { fmi2DoStepStatus, fmi2PendingStatus, fmi2LastSuccessfulTime, fmi2Terminated } fmi2StatusKind;
typedef void (*fmi2CallbackLogger)(fmi2ComponentEnvironment, fmi2String, fmi2Status, fmi2String, fmi2String, ...);
typedef struct {
    fmi2CallbackLogger logger;
    void* (*allocateMemory)(size_t, size_t);
    void (*freeMemory)(void*);
    void (*stepFinished)(fmi2ComponentEnvironment, fmi2Status);
    fmi2ComponentEnvironment componentEnvironment;
} fmi2CallbackFunctions;

/* value references: 0 status_at_s (Real parameter), 1 status (Integer parameter), 2 t_out (Real output:
   the end of the last step taken), 3 count (Integer output: the steps taken), 4 quiet (Integer parameter:
   1 = log nothing) */
typedef struct { fmi2CallbackFunctions cb; char name[64]; double status_at, t; int status, count, quiet; } Inst;

const char* fmi2GetTypesPlatform(void) { return "default"; }
const char* fmi2GetVersion(void) { return "2.0"; }

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String location,
                              const fmi2CallbackFunctions* cb, fmi2Boolean visible, fmi2Boolean logging) {
    Inst* s = calloc(1, sizeof(Inst));
    if (s == NULL) return NULL;
    if (cb) s->cb = *cb;
    snprintf(s->name, sizeof s->name, "%s", name ? name : "");
    s->status_at = 0.02;
    s->status = fmi2Warning;
    return s;
}
void fmi2FreeInstance(fmi2Component c) {
    const char* note = getenv("RC_STATUS_FREED"); /* a file that lists the instances freed, when set */
    if (note) { FILE* f = fopen(note, "a"); if (f) { fprintf(f, "%s\n", ((Inst*)c)->name); fclose(f); } }
    free(c);
}
fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cats[]) { return fmi2OK; }
fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean td, fmi2Real tol, fmi2Real t0, fmi2Boolean sd,
                               fmi2Real t1) { ((Inst*)c)->t = t0; return fmi2OK; }
fmi2Status fmi2EnterInitializationMode(fmi2Component c) { return fmi2OK; }
fmi2Status fmi2ExitInitializationMode(fmi2Component c) { return fmi2OK; }
fmi2Status fmi2Terminate(fmi2Component c) { return fmi2OK; }
fmi2Status fmi2Reset(fmi2Component c) { return fmi2Error; }

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]) {
    Inst* s = c;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] == 0) v[i] = s->status_at; else if (vr[i] == 2) v[i] = s->t; else return fmi2Error;
    }
    return fmi2OK;
}
fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[]) {
    Inst* s = c;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] == 1) v[i] = s->status; else if (vr[i] == 3) v[i] = s->count;
        else if (vr[i] == 4) v[i] = s->quiet; else return fmi2Error;
    }
    return fmi2OK;
}
fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real v[]) {
    for (size_t i = 0; i < n; i++) { if (vr[i] != 0) return fmi2Error; ((Inst*)c)->status_at = v[i]; }
    return fmi2OK;
}
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[]) {
    for (size_t i = 0; i < n; i++) {
        if (vr[i] == 1) ((Inst*)c)->status = v[i]; else if (vr[i] == 4) ((Inst*)c)->quiet = v[i];
        else return fmi2Error;
    }
    return fmi2OK;
}
fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetPrior) {
    Inst* s = c;
    if (t >= s->status_at - 1e-12) {
        char text[160];
        if (s->status == fmi2Warning)
            snprintf(text, sizeof text, "rc_status: sensor reading clipped");
        else
            snprintf(text, sizeof text, "rc_status: step from t = %g s: sensor failed, cannot step", t);
        if (s->cb.logger && !s->quiet)
            s->cb.logger(s->cb.componentEnvironment, s->name, (fmi2Status)s->status,
                         s->status == fmi2Warning ? "logStatusWarning" : "logStatusError", text);
        if (s->status != fmi2Warning) return (fmi2Status)s->status;
        s->t = t + h;
        s->count++;
        return fmi2Warning;
    }
    s->t = t + h;
    s->count++;
    return fmi2OK;
}

#define REFUSE(name, params) fmi2Status name params { return fmi2Error; }
REFUSE(fmi2GetBoolean, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[]))
REFUSE(fmi2GetString, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[]))
REFUSE(fmi2SetBoolean, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[]))
REFUSE(fmi2SetString, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[]))
REFUSE(fmi2GetFMUstate, (fmi2Component c, fmi2FMUstate* st))
REFUSE(fmi2SetFMUstate, (fmi2Component c, fmi2FMUstate st))
REFUSE(fmi2FreeFMUstate, (fmi2Component c, fmi2FMUstate* st))
REFUSE(fmi2SerializedFMUstateSize, (fmi2Component c, fmi2FMUstate st, size_t* size))
REFUSE(fmi2SerializeFMUstate, (fmi2Component c, fmi2FMUstate st, fmi2Byte b[], size_t size))
REFUSE(fmi2DeSerializeFMUstate, (fmi2Component c, const fmi2Byte b[], size_t size, fmi2FMUstate* st))
REFUSE(fmi2GetDirectionalDerivative, (fmi2Component c, const fmi2ValueReference u[], size_t nu,
       const fmi2ValueReference z[], size_t nz, const fmi2Real dv[], fmi2Real dz[]))
REFUSE(fmi2SetRealInputDerivatives, (fmi2Component c, const fmi2ValueReference vr[], size_t n,
       const fmi2Integer order[], const fmi2Real v[]))
REFUSE(fmi2GetRealOutputDerivatives, (fmi2Component c, const fmi2ValueReference vr[], size_t n,
       const fmi2Integer order[], fmi2Real v[]))
REFUSE(fmi2CancelStep, (fmi2Component c))
REFUSE(fmi2GetStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Status* v))
REFUSE(fmi2GetRealStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Real* v))
REFUSE(fmi2GetIntegerStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Integer* v))
REFUSE(fmi2GetBooleanStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Boolean* v))
REFUSE(fmi2GetStringStatus, (fmi2Component c, const fmi2StatusKind k, fmi2String* v))
'''

STATUS_MD = '''<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="rc_status" guid="{guid}" variableNamingConvention="flat">
  <CoSimulation modelIdentifier="rc_status" canHandleVariableCommunicationStepSize="true"
                canNotUseMemoryManagementFunctions="true"/>
  <LogCategories>
    <Category name="logStatusWarning"/>
    <Category name="logStatusError"/>
  </LogCategories>
  <ModelVariables>
    <ScalarVariable name="status_at_s" valueReference="0" causality="parameter" variability="fixed">
      <Real start="0.02"/>
    </ScalarVariable>
    <ScalarVariable name="status" valueReference="1" causality="parameter" variability="fixed">
      <Integer start="1"/>
    </ScalarVariable>
    <ScalarVariable name="quiet" valueReference="4" causality="parameter" variability="fixed">
      <Integer start="0"/>
    </ScalarVariable>
    <ScalarVariable name="t_out" valueReference="2" causality="output" variability="continuous" initial="exact">
      <Real start="0.0"/>
    </ScalarVariable>
    <ScalarVariable name="count" valueReference="3" causality="output" variability="discrete" initial="exact">
      <Integer start="0"/>
    </ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs>
      <Unknown index="4"/>
      <Unknown index="5"/>
    </Outputs>
  </ModelStructure>
</fmiModelDescription>
'''


@pytest.fixture(scope="module")
def stopper(tmp_path_factory) -> Path:
    """``RcStopper.fmu``, built with pythonfmu into a temporary folder."""
    from pythonfmu.builder import FmuBuilder

    tmp = tmp_path_factory.mktemp("stopper")
    script = tmp / "rc_stopper.py"
    script.write_text(STOPPER)
    return Path(FmuBuilder.build_FMU(script, dest=tmp / "out", canGetAndSetFMUstate=True, canSerializeFMUstate=True))


@pytest.fixture(scope="module")
def status_fmu(tmp_path_factory) -> Path:
    """``rc_status.fmu``: the C source above compiled with ``cc`` and zipped with its modelDescription."""
    tmp = tmp_path_factory.mktemp("status")
    (tmp / "rc_status.c").write_text(STATUS_C)
    so = tmp / "rc_status.so"
    proc = subprocess.run(["cc", "-shared", "-fPIC", "-O1", "-o", str(so), str(tmp / "rc_status.c")],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    fmu = tmp / "rc_status.fmu"
    with zipfile.ZipFile(fmu, "w") as zf:
        zf.writestr("modelDescription.xml", STATUS_MD.format(guid=f"{{{uuid.uuid4()}}}"))
        zf.write(so, "binaries/linux64/rc_status.so")
    return fmu


def _rigid_case(tmp: Path, stopper: Path | None, stop_time_s: float = 0.1, stopper_parameters: str = "") -> Path:
    """The paper's rigid-track case (xu2006-rigid.toml: vehicle, rigid track, wind, iterated master) shortened
    to ``stop_time_s``, with the stopper FMU as a fourth component fed the car body's position."""
    text = (ROOT / "scenarios" / "xu2006-rigid.toml").read_text()
    text = text.replace('"params/', f'"{(ROOT / "scenarios" / "params").as_posix()}/')
    text = text.replace('order = ["wind", "track", "vehicle"]', 'order = ["wind", "track", "vehicle", "stopper"]'
                        if stopper else 'order = ["wind", "track", "vehicle"]')
    text = text.replace("initialization_order = [\"wind\", \"track\", \"vehicle\"]",
                        'initialization_order = ["wind", "track", "vehicle", "stopper"]' if stopper else
                        'initialization_order = ["wind", "track", "vehicle"]')
    text = text.replace('channels = ["vehicle.*", "wind.*"]',
                        'channels = ["vehicle.*", "wind.*"' + (', "stopper.*"]' if stopper else "]"))
    text = text.replace("stop_time_s = 23.0", f"stop_time_s = {stop_time_s!r}")
    text = text.replace("transient_s = 4.0", "transient_s = 0.0\nend_cut_s = 0.0")
    if stopper:
        text += (f'\n[components.stopper]\nfmu = "{stopper.as_posix()}"\n[components.stopper.parameters]\n'
                 f'{stopper_parameters}\n[[connections]]\nfrom = "vehicle.x_carbody"\nto = "stopper.x_in"\n')
    path = tmp / ("with_stopper.toml" if stopper else "plain.toml")
    path.write_text(text)
    return path


def _cli(*args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    import os

    return subprocess.run([sys.executable, "-m", "railcosim.orchestrator.cli", *args], capture_output=True, text=True,
                          timeout=600, cwd=str(ROOT), env=None if env is None else {**os.environ, **env})


@pytest.fixture(scope="module")
def terminated_run(stopper, tmp_path_factory):
    """``railcosim run`` (in process, the iterated master) of the rigid case for 0.1 s with the stopper ending it
    at 0.05 s; and the same case without the stopper run for 0.05 s."""
    tmp = tmp_path_factory.mktemp("terminated")
    scen = _rigid_case(tmp, stopper)
    proc = _cli("run", str(scen), "--mode", "in-process", "--out", str(tmp / "out"), "--quiet", "--no-report",
                "--allow-unassessed")
    plain = _cli("run", str(_rigid_case(tmp, None, STOP_AT_S)), "--mode", "in-process", "--out", str(tmp / "plain"),
                 "--quiet", "--no-report", "--allow-unassessed")
    assert plain.returncode == 0, plain.stderr[-2000:]
    return proc, tmp / "out", tmp / "plain"


def test_a_terminating_fmu_ends_the_run_there_as_a_finished_run(terminated_run):
    """Exit 0, status ``terminated`` naming the component, the time and the FMU's message; the results end at
    0.05 s (the 0.1 s asked for not reached) and the note reaches stderr."""
    proc, out, _ = terminated_run
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "Traceback" not in proc.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "terminated"
    stop = summary["terminated"]
    assert stop["component"] == "stopper"
    assert stop["time_s"] == pytest.approx(STOP_AT_S, abs=1e-12)
    assert stop["step"] == 51  # the step from 0.05 s, not accepted
    assert stop["fmu_last_successful_time_s"] == pytest.approx(STOP_AT_S, abs=1e-12)  # pythonfmu: the step's start
    assert "end of the measured section at t = 0.05 s" in stop["message"]
    assert summary["simulated_time_s"] == pytest.approx(STOP_AT_S) and summary["macro_steps"] == 50
    assert "error" not in summary and not (out / "error.json").exists()
    res = Results.load(out / "results.npz")
    assert res.time_s[-1] == pytest.approx(STOP_AT_S) and res.time_s.size == 51
    assert "component stopper ended the simulation at t = 0.050000 s" in proc.stderr
    assert "end of the measured section" in proc.stderr


def test_the_terminated_run_is_assessed_on_what_was_computed(terminated_run):
    """The results and the safety indices of the terminated run are those of the same case run for 0.05 s
    without the stopper (a second run, its own assessment)."""
    _, out, plain = terminated_run
    a, b = Results.load(out / "results.npz"), Results.load(plain / "results.npz")
    np.testing.assert_array_equal(a.time_s, b.time_s)
    for name, arr in b.channels.items():
        np.testing.assert_array_equal(a.channels[name], arr, err_msg=name)
    sa, sb = (json.loads((d / "summary.json").read_text()) for d in (out, plain))
    for key in ("static_wheel_load_N", "Q_over_P_max", "dP_over_P0_max", "dQ_over_Q0_max"):
        assert key in sb
        assert sa[key] == sb[key], key


def test_integer_and_boolean_outputs_of_the_terminating_fmu_are_recorded(terminated_run):
    """``steps`` (Integer) counts the steps taken, ``past_half`` (Boolean) turns true at 25 ms, ``x_out`` is the
    car body's position at the start of each step (the input x_in, set at t_n): x0 + v (t − h)."""
    _, out, _ = terminated_run
    res = Results.load(out / "results.npz")
    t = res.time_s
    np.testing.assert_array_equal(res.channels["steps"], np.round(t / H))
    np.testing.assert_array_equal(res.channels["past_half"], (t >= 0.5 * STOP_AT_S - 1e-12).astype(float))
    assert res.units["steps"] == "" and set(np.unique(res.channels["past_half"])) == {0.0, 1.0}
    speed = 160.0 / 3.6
    np.testing.assert_allclose(res.channels["x_out"][1:], 30.0 + speed * (t[1:] - H), rtol=0, atol=1e-9)
    np.testing.assert_allclose(res.channels["x_carbody"], 30.0 + speed * t, rtol=0, atol=1e-9)


def test_fmpy_simulate_fmu_ends_the_stopper_at_the_same_time(stopper):
    """fmpy's own simulation loop stops such an FMU cleanly at its last successful time (its CS loop: on
    fmi2Discard it asks fmi2Terminated and samples at fmi2LastSuccessfulTime): 0.05 s, as railcosim."""
    from fmpy import simulate_fmu

    result = simulate_fmu(str(stopper), stop_time=0.1, step_size=H, output_interval=H,
                          output=["steps", "past_half"])
    assert result["time"][-1] == pytest.approx(STOP_AT_S)
    assert result["steps"][-1] == 50 and bool(result["past_half"][-1])


def test_libcosim_fails_the_step_instead(stopper, tmp_path):
    """libcosim (libcosimpy 0.0.6) makes no such distinction: fmi2Discard is ``step_result::failed`` and its
    fixed-step algorithm throws ("Step not complete"), so its execution stops at 0.05 s in the error state and
    every later step fails. Run in a child process (as the other libcosim tests)."""
    code = f"""
import json
from libcosimpy._internal import get_last_error_message
from libcosimpy.CosimEnums import CosimExecutionState
from libcosimpy.CosimExecution import CosimExecution
from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
from libcosimpy.CosimSlave import CosimLocalSlave
log_output_level(CosimLogLevel.ERROR)
ex = CosimExecution.from_step_size({round(H * 1e9)})
slave = CosimLocalSlave(fmu_path={str(stopper)!r}, instance_name="stopper")
ex.add_local_slave(slave)
ok = [ex.step() for _ in range(60)]
st = ex.status()
print(json.dumps({{"ok": ok, "time_ns": st.current_time, "error": st.state == CosimExecutionState.ERROR.value,
                   "message": get_last_error_message()}}))
"""
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    got = json.loads(proc.stdout.strip().splitlines()[-1])
    assert got["ok"] == [True] * 50 + [False] * 10 and got["time_ns"] == round(STOP_AT_S * 1e9)
    assert got["error"] and "stopper: Step not complete" in got["message"]


@pytest.mark.parametrize("algorithm", ["jacobi", "gauss-seidel", "gauss-seidel-iterative"])
def test_every_master_ends_at_the_terminating_step(stopper, algorithm, sweep, monkeypatch):
    """Through railcosim's master directly: a loop stopper.x_out → b.x_in, b.x_out → stopper.x_in (feedback, so
    the iterated master saves, restores and sweeps again); the run of 100 steps ends after 50 with the stop kept
    and every accepted step observed, whatever the algorithm, and a further step is refused."""
    from railcosim.orchestrator.fast_sweep import SWEEP_ENV
    from railcosim.orchestrator.fmu_component import FmuComponent
    from railcosim.orchestrator.master import ComponentTerminated, Execution, System, make_algorithm

    monkeypatch.setenv(SWEEP_ENV, sweep)
    a = FmuComponent("a", stopper, parameters={"stop_at_s": STOP_AT_S})
    b = FmuComponent("b", stopper, parameters={"stop_at_s": 1.0})
    seen: list[int] = []
    system = System([a, b], [("a.x_out", "b.x_in"), ("b.x_out", "a.x_in")], {"a.x_in": 1.0})
    ex = Execution(system, make_algorithm(algorithm), H, observers=[lambda n, t, st: seen.append(n)])
    try:
        assert ex.run(100) == 50
        assert (ex.algorithm._fast is not None) == (sweep == "compiled")
        assert ex.n == 50 and ex.time == pytest.approx(STOP_AT_S)
        assert isinstance(ex.termination, ComponentTerminated) and ex.termination.component == "a"
        assert ex.termination.step == 51 and seen == list(range(51))
        with pytest.raises(RuntimeError, match="the simulation has ended: a .* ended the simulation"):
            ex.step()
    finally:
        ex.terminate()


def test_an_fmu_failing_in_a_step_is_a_failure_with_its_status_and_log(stopper, tmp_path):
    """``raise`` in the slave's do_step: pythonfmu returns fmi2Fatal and logs the exception. The run fails
    (exit 1) with the status and the FMU's message on stderr and in summary.json, the results kept to 20 ms."""
    scen = _rigid_case(tmp_path, stopper, 0.1, "fail_at_s = 0.02")
    proc = _cli("run", str(scen), "--mode", "in-process", "--out", str(tmp_path / "out"), "--quiet", "--no-report",
                "--allow-unassessed")
    assert proc.returncode == 1
    assert "ImportError" not in proc.stderr and "Traceback" not in proc.stderr
    assert "fmi2DoStep returned fmi2Fatal" in proc.stderr and "sensor lost at t = 0.02 s" in proc.stderr
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["status"] == "failed"
    assert "fmi2Fatal" in summary["error"] and "sensor lost at t = 0.02 s" in summary["error"]
    assert Results.load(tmp_path / "out" / "results.npz").time_s[-1] == pytest.approx(0.02)


@pytest.fixture(params=["compiled", "python"])
def sweep(request) -> str:
    """The master's sweep over the FMUs: compiled (the default) or its Python reference (fast_sweep)."""
    return request.param


def _sweep_env(sweep: str, env: dict[str, str] | None = None) -> dict[str, str]:
    from railcosim.orchestrator.fast_sweep import SWEEP_ENV

    return {**(env or {}), SWEEP_ENV: sweep}


def _check_sweep(summary: dict, sweep: str) -> None:
    assert summary["coupling"]["sweep"] == "compiled" if sweep == "compiled" else (
        summary["coupling"]["sweep"].startswith("Python"))


def _status_case(tmp: Path, fmu: Path, status: int, quiet: int = 0) -> Path:
    scen = tmp / f"status{status}_{quiet}.toml"
    scen.write_text(f"""
[simulation]
stop_time_s = 0.05
step_size_s = {H!r}
[algorithm]
name = "jacobi"
[record]
channels = ["s.t_out", "s.count"]
[components.s]
fmu = "{fmu.as_posix()}"
[components.s.parameters]
status_at_s = 0.02
status = {status}
quiet = {quiet}
""")
    return scen


@pytest.mark.parametrize("quiet", [0, 1])
def test_an_fmu_returning_fmi2warning_is_logged_once_and_counted(status_fmu, tmp_path, quiet, sweep):
    """rc_status returns fmi2Warning in every step from 20 ms (30 steps, 0.02 .. 0.049 s), logging a warning
    message (``quiet = 0``) or nothing (``quiet = 1``). The run goes on to its end (exit 0, status ok, every step
    taken); the warning reaches stderr once and summary.json with its count and times: as the FMU's logged
    message, or as the call's status where it logged none."""
    proc = _cli("run", str(_status_case(tmp_path, status_fmu, 1, quiet)), "--out", str(tmp_path / "out"), "--quiet",
                "--no-report", "--allow-unassessed", env=_sweep_env(sweep))
    assert proc.returncode == 0, proc.stderr[-2000:]
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["status"] == "ok"
    _check_sweep(summary, sweep)
    (w,) = summary["warnings"]
    assert w["component"] == "s" and w["status"] == "fmi2Warning" and w["count"] == 30
    assert w["first_time_s"] == pytest.approx(0.02) and w["last_time_s"] == pytest.approx(0.049)
    if quiet:
        assert w["function"] == "fmi2DoStep" and w["message"] == ""
        assert proc.stderr.count("fmi2DoStep returned fmi2Warning") == 1
    else:
        assert w["function"] == "logger" and w["message"] == "rc_status: sensor reading clipped"
        assert proc.stderr.count("sensor reading clipped") == 1
    assert "warning from FMU s (rc_status.fmu) in the step from t = 0.02 s" in proc.stderr
    res = Results.load(tmp_path / "out" / "results.npz")
    np.testing.assert_array_equal(res.channels["count"], np.round(res.time_s / H))
    np.testing.assert_allclose(res.channels["t_out"], res.time_s, rtol=0, atol=1e-15)


def test_an_fmu_returning_fmi2error_fails_the_run_with_its_status_and_message(status_fmu, tmp_path, sweep):
    proc = _cli("run", str(_status_case(tmp_path, status_fmu, 3)), "--out", str(tmp_path / "out"), "--quiet",
                "--no-report", "--allow-unassessed", env=_sweep_env(sweep))
    assert proc.returncode == 1 and "Traceback" not in proc.stderr
    assert "doStep at t = 0.02 s (h = 0.001 s) failed: fmi2DoStep returned fmi2Error" in proc.stderr
    assert "[fmi2Error] rc_status: step from t = 0.02 s: sensor failed, cannot step" in proc.stderr
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["status"] == "failed" and "fmi2Error" in summary["error"]
    _check_sweep(summary, sweep)
    assert Results.load(tmp_path / "out" / "results.npz").time_s[-1] == pytest.approx(0.02)


@pytest.mark.parametrize("status, freed", [(3, True), (4, False)])
def test_an_fmu_that_failed_is_freed_unless_fatal(status_fmu, tmp_path, status, freed, sweep):
    """FMI 2.0 §2.1.3: after fmi2Error the instance may only be reset or freed, and railcosim frees it (no
    fmi2Terminate); after fmi2Fatal no call is allowed at all, and none is made. rc_status lists the instances
    its fmi2FreeInstance freed in $RC_STATUS_FREED."""
    note = tmp_path / "freed.txt"
    proc = _cli("run", str(_status_case(tmp_path, status_fmu, status)), "--out", str(tmp_path / "out"), "--quiet",
                "--no-report", env=_sweep_env(sweep, {"RC_STATUS_FREED": str(note)}))
    assert proc.returncode == 1 and "Traceback" not in proc.stderr
    assert f"fmi2DoStep returned {'fmi2Error' if status == 3 else 'fmi2Fatal'}" in proc.stderr
    assert (note.read_text().split() if note.exists() else []) == (["s"] if freed else [])


def test_a_warning_logged_by_a_pythonfmu_slave_reaches_the_summary(stopper, tmp_path, sweep, monkeypatch):
    """A message the stopper logs with status fmi2Warning (its call returns fmi2OK) is a warning too."""
    from railcosim.orchestrator.fast_sweep import SWEEP_ENV
    from railcosim.orchestrator.fmu_component import FmuComponent
    from railcosim.orchestrator.master import Execution, System, make_algorithm

    monkeypatch.setenv(SWEEP_ENV, sweep)

    a = FmuComponent("a", stopper, parameters={"stop_at_s": 1.0, "warn_at_s": 0.003})
    ex = Execution(System([a], [], {"a.x_in": 2.0}), make_algorithm("jacobi"), H)
    try:
        ex.run(5)
    finally:
        ex.terminate()
    assert [(w["function"], w["message"], w["first_time_s"]) for w in a.warnings] == [
        ("logger", "sensor reading clipped at t = 0.003 s", 0.003), ("logger", "sensor reading clipped at t = 0.004 s",
                                                                     0.004)]


def test_a_non_finite_output_ends_the_step_with_the_same_error_in_either_sweep(stopper, monkeypatch):
    """The stopper passes its input on: given NaN, its output x_out is NaN, and the master refuses it
    (CouplingError naming the signal and the step), the compiled sweep as the Python one."""
    from railcosim.orchestrator.fast_sweep import SWEEP_ENV
    from railcosim.orchestrator.fmu_component import FmuComponent
    from railcosim.orchestrator.master import CouplingError, Execution, System, make_algorithm

    got = []
    for sweep in ("compiled", "python"):
        monkeypatch.setenv(SWEEP_ENV, sweep)
        a = FmuComponent("a", stopper, parameters={"stop_at_s": 1.0})
        b = FmuComponent("b", stopper, parameters={"stop_at_s": 1.0})
        ex = Execution(System([a, b], [("a.x_out", "b.x_in")], {"a.x_in": 1.0}), make_algorithm("gauss-seidel"), H)
        try:
            ex.run(2)
            assert (ex.algorithm._fast is not None) == (sweep == "compiled")
            a.set_inputs({"x_in": float("nan")})  # what a's next step passes on
            with pytest.raises(CouplingError) as err:
                ex.step()
            got.append((str(err.value), err.value.signal, err.value.step, ex.last_outputs("a")[1].copy()))
        finally:
            ex.terminate()
    (ma, sa, na, la), (mb, sb, nb, lb) = got
    assert ma == mb and sa == sb == "a.x_out" and na == nb == 3
    assert "non-finite output a.x_out from component 'a' in step 3" in ma
    assert np.isnan(la).all() and np.isnan(lb).all()
