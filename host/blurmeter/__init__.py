"""blurmeter: measure motion blur against known velocity.

The public API is re-exported here; see ``docs/method.md`` for the method.

>>> from blurmeter import analyze
"""

__version__ = "0.1.0"
