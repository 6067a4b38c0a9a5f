from torchrl_has.data.her import GoalRelabelBuffer, her_ratio
from torchrl_has.data.transitions import TransitionBuilder, option_run_lengths, switch_rate

__all__ = ["GoalRelabelBuffer", "TransitionBuilder", "her_ratio", "option_run_lengths", "switch_rate"]
