"""The one exception type that users see: bad input named by file, line or field."""


class InputError(ValueError):
    """Bad user input (a mocap file, a robot YAML, a scenario, ...).

    The message always names where the problem is (file and line, or field) and what was expected.
    """

    def __init__(self, where: str, problem: str):
        self.where = where
        self.problem = problem
        super().__init__(f"{where}: {problem}")
