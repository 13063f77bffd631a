pytest_plugins = ["pytester"]


import pytest  # noqa: E402


def _standing(backend: str, ticks: int = 200):
    """The robot put down flat and held by a joint PD (gains low enough for dt = 1 ms on
    every engine) for ``ticks`` steps: both soles loaded. The plant is returned open (use it
    as a context manager to close it)."""
    from stridelab.core.plant import PlantSettings
    from stridelab.core.registry import make_plant
    from stridelab.core.robot import RobotParams
    from stridelab.core.state import RobotState

    robot = RobotParams()
    p = make_plant(backend, robot, PlantSettings())
    p.reset(RobotState.standing(robot))
    for _ in range(ticks):
        s = p.state()
        p.step(-200.0 * s.q - 5.0 * s.dq)
    return p


@pytest.fixture
def standing():
    """``standing(backend, ticks=200)``: a plant of the standing robot (`_standing`)."""
    return _standing
