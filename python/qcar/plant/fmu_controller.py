"""A co-simulation FMU as a controller, run through FMPy (``--controller K.fmu``).

A controller made in Simulink, OpenModelica or any FMI 2.0 tool runs on qcar's rig as qcar's own
controllers do: once per sample time it is handed the measured sensors and answers a force
command, which the rig applies one sample later. The FMU must have Real inputs named after the
sensors it reads (``z_C_ddot`` [m/s^2], ``phi`` [rad], ``z_C_dot`` [m/s]: the measured values, not
deviations from a trim) and one Real output ``F_cmd`` [N]. Each update sets the inputs, steps the
FMU over one sample time and reads ``F_cmd``: the command from the sensors at the step's start
(sample and hold). Its DefaultExperiment stepSize, when it states one, must be the loop's Ts.

Nothing here can prove such a controller stable: qcar has no linearisation of it, so the HIL gate
treats it as uncertified.
"""
from __future__ import annotations

import atexit
import math
import os
import shutil
import threading
from pathlib import Path

__all__ = ["FmuControllerError", "FmuModel", "SENSOR_INPUTS"]

SENSOR_INPUTS = ("z_C_ddot", "phi", "z_C_dot")

# FMPy changes the process's working directory while it loads an FMU's library (so that the
# library finds its neighbours) and changes it back to the one it found, but only when the load
# succeeds. The batch makes one instance per run from its C++ threads; two loads at once leave the
# process in the FMU's binaries folder, so loads are taken one at a time, and the directory is put
# back here whatever the load did.
_LOADING = threading.Lock()


class FmuControllerError(ValueError):
    """An FMU qcar cannot run as a controller; the message names the file and the problem."""


def _fmpy():
    try:
        import fmpy
        from fmpy.fmi2 import FMU2Slave
    except ImportError:
        raise FmuControllerError("an FMU controller needs FMPy: pip install 'qcar[fmu]' (or pip install fmpy)") from None
    return fmpy, FMU2Slave


class FmuModel:
    """An FMU checked as a controller and unpacked once (each runtime is a new instance of it)."""

    def __init__(self, path):
        fmpy, _ = _fmpy()
        self.path = Path(path)
        where = str(self.path)
        if not self.path.is_file():
            raise FmuControllerError(f"controller {where}: no such file")
        try:
            md = fmpy.read_model_description(where, validate=True)
        except Exception as exc:  # FMPy raises plain exceptions for a bad zip or XML
            raise FmuControllerError(f"controller {where}: not a valid FMU ({exc})") from None
        if md.fmiVersion != "2.0":
            raise FmuControllerError(f"controller {where}: FMI {md.fmiVersion}; qcar runs FMI 2.0 co-simulation FMUs")
        if md.coSimulation is None:
            raise FmuControllerError(f"controller {where}: not a co-simulation FMU (model exchange only)")
        if "linux64" not in fmpy.supported_platforms(where):
            raise FmuControllerError(f"controller {where}: has no linux64 binary (it has "
                                     f"{', '.join(fmpy.supported_platforms(where)) or 'none'})")
        inputs = {v.name: v for v in md.modelVariables if v.causality == "input"}
        outputs = {v.name: v for v in md.modelVariables if v.causality == "output"}
        unknown = sorted(set(inputs) - set(SENSOR_INPUTS))
        if unknown:
            raise FmuControllerError(f"controller {where}: inputs {unknown} are not sensors; a controller FMU's "
                                     f"inputs are named from {list(SENSOR_INPUTS)}")
        if not inputs:
            raise FmuControllerError(f"controller {where}: has no inputs; it needs some of {list(SENSOR_INPUTS)}")
        if "F_cmd" not in outputs:
            raise FmuControllerError(f"controller {where}: has no output F_cmd (the force command [N]); "
                                     f"its outputs: {sorted(outputs) or 'none'}")
        for v in [*inputs.values(), outputs["F_cmd"]]:
            if v.type != "Real":
                raise FmuControllerError(f"controller {where}: {v.name} is {v.type}, must be Real")
        self.description = md
        self.inputs = [(SENSOR_INPUTS.index(n), inputs[n].valueReference) for n in SENSOR_INPUTS if n in inputs]
        self.output = outputs["F_cmd"].valueReference
        exp = md.defaultExperiment
        self.Ts = float(exp.stepSize) if exp is not None and exp.stepSize is not None else None
        self._dir = None
        self._lock = threading.Lock()

    def check_sample_time(self, Ts: float) -> None:
        if self.Ts is not None and not math.isclose(self.Ts, Ts, rel_tol=1e-12, abs_tol=0.0):
            raise FmuControllerError(f"controller {self.path}: its sample time (DefaultExperiment stepSize) "
                                     f"{self.Ts} s differs from the loop's Ts = {Ts} s")

    def unpacked(self) -> str:
        """The FMU's folder, unpacked on first use and removed at exit."""
        with self._lock:
            if self._dir is None:
                fmpy, _ = _fmpy()
                self._dir = fmpy.extract(str(self.path))
                atexit.register(shutil.rmtree, self._dir, True)
            return self._dir

    def runtime(self, Ts: float) -> "FmuRuntime":
        self.check_sample_time(Ts)
        return FmuRuntime(self, Ts)


class FmuRuntime:
    """One instance of the controller FMU, stepped at Ts: ``update(y) -> F_cmd``, ``reset()``."""

    def __init__(self, model: FmuModel, Ts: float):
        _, FMU2Slave = _fmpy()
        self.model, self.Ts = model, float(Ts)
        md = model.description
        unpacked = model.unpacked()
        with _LOADING:
            cwd = os.getcwd()
            try:
                self._fmu = FMU2Slave(guid=md.guid, unzipDirectory=unpacked,
                                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName="qcar_controller")
            except Exception as exc:  # FMPy raises plain exceptions for a library that does not load
                raise FmuControllerError(f"controller {model.path}: its linux64 library does not load ({exc})") from None
            finally:
                os.chdir(cwd)
        self._fmu.instantiate()
        self._vr_in = [vr for _, vr in model.inputs]
        self._idx_in = [i for i, _ in model.inputs]
        self._k = 0
        self._initialised = False
        self.reset()

    def reset(self) -> None:
        if self._initialised:
            self._fmu.reset()
        self._fmu.setupExperiment(startTime=0.0)
        self._fmu.enterInitializationMode()
        self._fmu.exitInitializationMode()
        self._initialised = True
        self._k = 0

    def update(self, y) -> float:
        self._fmu.setReal(self._vr_in, [float(y[i]) for i in self._idx_in])
        self._fmu.doStep(currentCommunicationPoint=self._k * self.Ts, communicationStepSize=self.Ts)
        self._k += 1
        u = self._fmu.getReal([self.model.output])[0]
        if not math.isfinite(u):
            raise FmuControllerError(f"controller {self.model.path}: F_cmd = {u} at t = {self._k * self.Ts:g} s")
        return u

    def close(self) -> None:
        if self._fmu is not None:
            self._fmu.terminate()
            self._fmu.freeInstance()
            self._fmu = None

    def __del__(self):
        try:
            self.close()
        except Exception:  # an interpreter at exit may already have unloaded the library
            pass
