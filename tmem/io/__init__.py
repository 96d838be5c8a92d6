"""Writers: one run's files, Rerun recordings, plots, output folders. Writers never run
simulations; the drivers (``tmem.cli``, ``tmem.campaign``, ``tmem.paper_cases``) do."""
