"""A fleet's bag archive through mobman-process's pipeline, on Ray (the extra [fleet]), with one report.

* :mod:`.run`: the task per bag and the run (resumable);
* :mod:`.rows`: a bag's summary rows (pure);
* :mod:`.report`: the Parquet table, the summary text and plot.
"""
