"""Test FMU whose constructor raises for the instance name "explode" (the build instantiates
it as "dummyInstance"), to test a host against a failed fmi2Instantiate."""
from fmus.fmu_base import PamFmuBase


class FailingCtorTest(PamFmuBase):
    description = "Test-only FMU that cannot be instantiated under the name 'explode'"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        if kwargs["instance_name"] == "explode":
            raise RuntimeError("constructor refused on purpose")
        self.add_real("y", "output", "1", "Always 0")

    def step(self, current_time, step_size):
        return True
