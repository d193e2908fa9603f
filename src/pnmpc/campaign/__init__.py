"""Campaigns: many closed-loop runs over scenario keys, plant perturbations and seeds, on Dask.

::

    from pnmpc.campaign import load_campaign, run_campaign
    spec = load_campaign("robustness")          # a built-in name, or a campaign file
    outcome = run_campaign(spec, "runs/robustness", workers=2)
    print(outcome.counts())

The file format is in :mod:`pnmpc.campaign.spec`; the table's columns in
:mod:`pnmpc.campaign.table`; ``docs/campaigns.md`` says how to use a Dask
cluster.  Importing this package loads neither Dask nor acados: running a
campaign needs the ``pnmpc[campaign]`` extra (``dask[distributed]``, ``pyarrow``).
"""

from .identity import run_id_of
from .runner import CampaignOutcome, local_client, require_dask, run_campaign
from .spec import (
    PERTURBATIONS,
    TEST_FAULTS_ENV,
    CampaignSpec,
    Fault,
    RunSpec,
    builtin_campaigns,
    load_campaign,
    parse_campaign,
)
from .table import METRIC_COLUMNS, read_table, table_rows, write_table
from .worker import RunStatus, execute_run

__all__ = [
    "METRIC_COLUMNS",
    "PERTURBATIONS",
    "TEST_FAULTS_ENV",
    "CampaignOutcome",
    "CampaignSpec",
    "Fault",
    "RunSpec",
    "RunStatus",
    "builtin_campaigns",
    "execute_run",
    "load_campaign",
    "local_client",
    "parse_campaign",
    "read_table",
    "require_dask",
    "run_campaign",
    "run_id_of",
    "table_rows",
    "write_table",
]
