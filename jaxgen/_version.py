"""The version of jaxgen (read by the build backend and by ``jaxgen.__version__``)."""

__version__ = "0.1.0"
