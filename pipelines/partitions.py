"""One partition per data set: every folder under the data root that follows the capture format.

The list is read when the code location loads, so a new data-set folder becomes a partition on
the next reload (in the UI: "Reload definitions"), without any code change.
"""

import dagster as dg

from motion.capture import list_datasets
from pipelines.settings import data_root

datasets = dg.StaticPartitionsDefinition(list_datasets(data_root()))
