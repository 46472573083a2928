"""Learning the context belief from simulated experience (issue 14; the paper's future work).

``activetrack dataset`` runs the simulator and writes, per cycle, the learned belief's inputs
(:data:`tracker.context_learned.FEATURE_NAMES`) and the true context
(:func:`hsr_bridge.evaluation.true_context`); ``activetrack train-context`` fits the GRU of
:mod:`tracker.context_learned` on it and measures it against the naive-Bayes belief. torch is
needed for training only (the ``learn`` extra).
"""

from ._dataset import DatasetEpisode as DatasetEpisode
from ._dataset import load_dataset as load_dataset
from ._dataset import record_episode as record_episode
from ._dataset import write_dataset as write_dataset
from ._metrics import context_scores as context_scores
from ._train import fit_gru as fit_gru
from ._train import predict_sequence as predict_sequence
