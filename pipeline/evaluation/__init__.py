"""Evaluation of the estimates against EMG: the comparison RMSE(EMG − A) vs RMSE(EMG − A_mod)
and the study report."""
