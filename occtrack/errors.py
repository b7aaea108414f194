"""Errors that occtrack reports to users without a traceback."""


class InputError(ValueError):
    """Bad user input (a file, an option, a field): the message names the field and the problem."""


class RemotePlanningError(RuntimeError):
    """A planner in another process (a planning service) refused a request or did not answer."""
