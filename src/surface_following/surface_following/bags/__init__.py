"""rosbag2 (MCAP) bags: writing, reading, salvaging and repairing them, and a run's data as
arrays. What callers import; the modules by concern:

- :mod:`.format`: names, ``custom_data`` keys, records, message types;
- :mod:`.errors`: :class:`BagError` and its kinds;
- :mod:`.writer`: :class:`BagWriter` (as Jazzy's recorder writes);
- :mod:`.reader`: :func:`open_bag`, :func:`inspect`, :func:`read_raw` — the one reader;
- :mod:`.salvage`: :func:`salvage_mcap` — the one salvager of unfinished MCAP files;
- :mod:`.repair`: :func:`repair` (``bag repair``);
- :mod:`.run_data`, :mod:`.run_params`, :mod:`.decode`, :mod:`.run_loader`: a run's
  arrays, its parameters, the CDR decoding, :func:`load_run`.
"""

from surface_following.bags.errors import (
    BagError,
    BagReadError,
    MissingTopicError,
    NotABagError,
    ParamsError,
    TopicTypeError,
    TruncatedBagError,
)
from surface_following.bags.format import (
    CUSTOM_PREFIX,
    LOST_MESSAGES_KEY,
    MCAP_MAGIC,
    METADATA_FILE,
    PARAMS_FILES_KEY,
    PARAMS_KEY,
    RECORD_COMMAND_KEY,
    REPAIRED_KEY,
    RUN_PARAMS_FILE,
    STAMP_CLOCK_KEY,
    TOPIC_NAMES_KEY,
    VERSION_KEY,
    BagInfo,
    BagMessage,
    RawMessage,
    TopicInfo,
    TopicSpec,
    message_definition,
    params_key,
    typestore,
)
from surface_following.bags.reader import (
    Bag,
    BagTopic,
    inspect,
    open_bag,
    read_messages,
    read_raw,
)
from surface_following.bags.repair import RepairResult, repair
from surface_following.bags.run_data import (
    OPTIONAL_TOPICS,
    REQUIRED_TOPICS,
    TOPIC_TYPES,
    JointSeries,
    NormalSeries,
    PhaseMessages,
    PointSeries,
    RunData,
    ScalarSeries,
    StatusSeries,
    VectorSeries,
    WallSeries,
    WrenchSeries,
)
from surface_following.bags.run_loader import incompleteness, load_run
from surface_following.bags.run_params import REQUIRED_PARAMS, parse_params_text
from surface_following.bags.salvage import Salvage, salvage_mcap
from surface_following.bags.writer import BagWriter

__all__ = [
    "CUSTOM_PREFIX",
    "LOST_MESSAGES_KEY",
    "MCAP_MAGIC",
    "METADATA_FILE",
    "OPTIONAL_TOPICS",
    "PARAMS_FILES_KEY",
    "PARAMS_KEY",
    "RECORD_COMMAND_KEY",
    "REPAIRED_KEY",
    "REQUIRED_PARAMS",
    "REQUIRED_TOPICS",
    "RUN_PARAMS_FILE",
    "STAMP_CLOCK_KEY",
    "TOPIC_NAMES_KEY",
    "TOPIC_TYPES",
    "VERSION_KEY",
    "Bag",
    "BagError",
    "BagInfo",
    "BagMessage",
    "BagReadError",
    "BagTopic",
    "BagWriter",
    "JointSeries",
    "MissingTopicError",
    "NormalSeries",
    "NotABagError",
    "ParamsError",
    "PhaseMessages",
    "PointSeries",
    "RawMessage",
    "RepairResult",
    "RunData",
    "Salvage",
    "ScalarSeries",
    "StatusSeries",
    "TopicInfo",
    "TopicSpec",
    "TopicTypeError",
    "TruncatedBagError",
    "VectorSeries",
    "WallSeries",
    "WrenchSeries",
    "incompleteness",
    "inspect",
    "load_run",
    "message_definition",
    "open_bag",
    "params_key",
    "parse_params_text",
    "read_messages",
    "read_raw",
    "repair",
    "salvage_mcap",
    "typestore",
]
