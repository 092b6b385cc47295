"""One module per thesis experiment; the notebooks and the tests call these.

Each experiment module offers a ``run(...)`` function (or a few) returning pandas tables,
matplotlib figures and a dict of key figures made with :func:`figure`.
"""

from visnav.experiments._report import (figure, figures_table, fmt, paragraph, settings_table,
                                        show_table, table_html, write_figures)

__all__ = ["figure", "figures_table", "fmt", "paragraph", "settings_table", "show_table", "table_html",
           "write_figures"]
