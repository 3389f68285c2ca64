"""Py3Gain, an FMI 3.0 co-simulation FMU built with pythonfmu3: y = k*u + b + n, negated when
`negate`, computed whenever y is read (direct feedthrough, declared as y depending on u).

Value references (registration order): time 0 (independent), u 1 (Float64 input, start 0),
y 2 (Float64 output), k 3 (Float64 parameter, start 2), b 4 (Float64 parameter, start 0),
n 5 (Int32 parameter, start 0), negate 6 (Boolean parameter, start false). The parameters are
fixed. A doStep whose communication point is not the FMU's own time (the first
communication point, then advanced by each step) returns fmi3Error, logged.
"""
from pythonfmu3 import Boolean, Float64, Fmi3Causality, Fmi3Slave, Fmi3Status, Fmi3Variability, Int32
from pythonfmu3.fmi3slave import Fmi3StepResult


class Py3Gain(Fmi3Slave):

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.description = "y = k*u + b + n, negated when negate (foreign-style test FMU)"
        self.time = None  # the start time; see do_step
        self.u = 0.0
        self.k = 2.0
        self.b = 0.0
        self.n = 0
        self.negate = False
        fixed = dict(causality=Fmi3Causality.parameter, variability=Fmi3Variability.fixed)
        self.register_variable(Float64("time", causality=Fmi3Causality.independent,
                                       variability=Fmi3Variability.continuous,
                                       getter=self.current_time))
        self.register_variable(Float64("u", causality=Fmi3Causality.input, start=0.0))
        self.register_variable(Float64("y", causality=Fmi3Causality.output, getter=self.output))
        self.register_variable(Float64("k", **fixed))
        self.register_variable(Float64("b", **fixed))
        self.register_variable(Int32("n", **fixed))
        self.register_variable(Boolean("negate", **fixed))

    def output(self) -> float:
        y = self.k * self.u + self.b + self.n
        return -y if self.negate else y

    def to_xml(self, model_options=dict()):
        """pythonfmu3's model description, with y's dependency on u declared (pythonfmu3 0.3.4
        writes no dependencies attribute, which in FMI 3.0 means: on every input)."""
        root = super().to_xml(model_options)
        refs = {v.name: str(v.value_reference) for v in self.vars.values()}
        for output in root.find("ModelStructure").iter("Output"):
            if output.get("valueReference") == refs["y"]:
                output.set("dependencies", refs["u"])
        return root

    def current_time(self) -> float:
        return 0.0 if self.time is None else self.time

    def setup_experiment(self, start_time: float):
        self.time = start_time

    def do_step(self, current_time: float, step_size: float):
        if self.time is None:
            # pythonfmu3 0.3.4 never calls setup_experiment: fmi3EnterInitializationMode's
            # startTime does not reach Python, so the first communication point is the start
            self.time = current_time
        if abs(current_time - self.time) > 1e-9 * (1 + abs(current_time)):
            self.log(f"doStep: communication point {current_time!r} is not Py3Gain's time {self.time!r}",
                     Fmi3Status.error, "logStatusError")
            return Fmi3StepResult(status=Fmi3Status.error)
        self.time = current_time + step_size
        return True
