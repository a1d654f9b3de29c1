"""luojia_map.survey: the dense survey cloud, and the cleaning of every map.

- :mod:`.store`: the scan store, every deskewed scan of a run streamed to disk;
- :mod:`.feed`: each scan into the store, and into the final pass's tiles, while mapping;
- :mod:`.final_pass`: the store at the final poses → survey.ply, the cleaned map.ply and
  occupancy grid (noise: returns no other scan confirms; dynamic: DUFOMap's rule);
- :mod:`.cloud`: survey.ply (x y z with an offset, intensity, time, scan);
- :mod:`.source`: the input less the Livox-tagged noise returns;
- :mod:`.cleaning`: ``report.json["cleaning"]``.
"""

from luojia_map.survey.cleaning import CleaningReport, MapCleaning
from luojia_map.survey.cloud import SURVEY_FILE, SurveyCloud, read_survey, write_survey
from luojia_map.survey.feed import SurveyFeed
from luojia_map.survey.final_pass import Poses, SurveyResult, final_pass
from luojia_map.survey.source import TaggedNoiseDropped
from luojia_map.survey.store import ScanStore, StoredScan

__all__ = [
    "SURVEY_FILE",
    "CleaningReport",
    "MapCleaning",
    "Poses",
    "ScanStore",
    "StoredScan",
    "SurveyCloud",
    "SurveyFeed",
    "SurveyResult",
    "TaggedNoiseDropped",
    "final_pass",
    "read_survey",
    "write_survey",
]
