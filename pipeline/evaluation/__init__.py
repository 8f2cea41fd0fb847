"""Evaluation of the estimates against EMG: the comparison RMSE(EMG − A) vs RMSE(EMG − A_mod)
and the study report (:mod:`.compare`, :mod:`.report`); the comparison designs and the trial
and study evaluation under them (:mod:`.designs`, :mod:`.windows`, :mod:`.evaluate`,
:mod:`.study_evaluation`); subject-level statistics (:mod:`.statistics`); K_hist identified
from the EMG (:mod:`.k_fit`)."""
