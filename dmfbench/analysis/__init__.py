"""Analysis: records in, tables, statistics, verdicts and figures out.

Reading results folders into tables (``results``), paired statistics (``stats``), the paper's
claims judged (``verdicts``, calibrated by ``simulate``), comparisons between arms
(``comparisons``), the report and its figures (``report``, ``figures``) and how numbers and
names are shown (``display``). It never trains: nothing here imports ``dmfbench.rl.training``.
"""
