"""The analyst's side: metrics from the logs, the seed's tables, statistics, figures, export.

``extract`` reads one attempt's MCAP log; ``collect`` gathers a study from the data folder (with
a cache keyed by each file's content hash); ``tables``, ``stats`` and ``figures`` make the
report's parts and ``report`` writes them all (``study report``).
"""
