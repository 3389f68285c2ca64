"""Py3Integrator, an FMI 3.0 co-simulation FMU built with pythonfmu3: x' = k*u, exact for an
input held over the step (x += k*u*h); x = x0 at the end of initialisation; steps counts the
steps. Its model structure is pythonfmu3's own: no dependencies attribute on x (in FMI 3.0 that
means x depends on every input, although it has no feedthrough).

Value references (registration order): time 0 (independent), u 1 (Float64 input, start 0),
x 2 (Float64 output), k 3 (Float64 parameter, start 1), x0 4 (Float64 parameter, start 0),
steps 5 (Int32 output). The parameters are fixed. A doStep whose communication point is not the
FMU's own time (the first communication point, then advanced by each step)
returns fmi3Error, logged.
"""
from pythonfmu3 import Float64, Fmi3Causality, Fmi3Slave, Fmi3Status, Fmi3Variability, Int32
from pythonfmu3.fmi3slave import Fmi3StepResult


class Py3Integrator(Fmi3Slave):

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.description = "x' = k*u, x(0) = x0, steps counted (foreign-style test FMU)"
        self.time = None  # the start time; see do_step
        self.u = 0.0
        self.x = 0.0
        self.k = 1.0
        self.x0 = 0.0
        self.steps = 0
        fixed = dict(causality=Fmi3Causality.parameter, variability=Fmi3Variability.fixed)
        self.register_variable(Float64("time", causality=Fmi3Causality.independent,
                                       variability=Fmi3Variability.continuous,
                                       getter=self.current_time))
        self.register_variable(Float64("u", causality=Fmi3Causality.input, start=0.0))
        self.register_variable(Float64("x", causality=Fmi3Causality.output, getter=self.state))
        self.register_variable(Float64("k", **fixed))
        self.register_variable(Float64("x0", **fixed))
        self.register_variable(Int32("steps", causality=Fmi3Causality.output,
                                     variability=Fmi3Variability.discrete))
        self.initializing = True

    def state(self) -> float:
        return self.x0 if self.initializing else self.x

    def current_time(self) -> float:
        return 0.0 if self.time is None else self.time

    def setup_experiment(self, start_time: float):
        self.time = start_time

    def exit_initialization_mode(self):
        self.initializing = False
        self.x = self.x0
        self.steps = 0

    def do_step(self, current_time: float, step_size: float):
        if self.time is None:
            # pythonfmu3 0.3.4 never calls setup_experiment: fmi3EnterInitializationMode's
            # startTime does not reach Python, so the first communication point is the start
            self.time = current_time
        if abs(current_time - self.time) > 1e-9 * (1 + abs(current_time)):
            self.log(f"doStep: communication point {current_time!r} is not Py3Integrator's time {self.time!r}",
                     Fmi3Status.error, "logStatusError")
            return Fmi3StepResult(status=Fmi3Status.error)
        self.x += self.k * self.u * step_size
        self.steps += 1
        self.time = current_time + step_size
        return True
