"""Reporting: what a run directory shows a reader.

``summary`` (the terminal and Markdown summary, ``liftbench report``), ``figures`` (shared figure
helpers), ``arm_plots`` (the arm, problems, plans), ``run_plots`` (statistics of a run),
``search_plots`` (the lattice search pictures), ``animation`` (GIF), ``thesis`` (the thesis's
worked examples), ``ompl_log`` (OMPL benchmark logs), ``arena`` (Planner Arena) and ``compare``
(two run directories against each other, ``liftbench compare``).
"""
