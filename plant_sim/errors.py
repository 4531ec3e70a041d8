"""The plant's small exception tree: every bad input ends as one of these, with a
message that names the file, the field, what is wrong and how to fix it."""


class PlantInputError(ValueError):
    """A parameter or scenario file cannot be used as given."""


class ParameterError(PlantInputError):
    """A wagon parameter file is malformed."""


class ScenarioError(PlantInputError):
    """A scenario file is malformed."""
