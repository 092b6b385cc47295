"""One module per thesis experiment; the notebooks and the tests call these.

Each experiment module offers a ``run(...)`` function (or a few) returning pandas tables,
matplotlib figures and a dict of key figures made with :func:`figure`.
"""

from visnav.experiments._report import figure, write_figures

__all__ = ["figure", "write_figures"]
