from torchrl_has.data.her import GoalRelabelBuffer, her_ratio
from torchrl_has.data.storage import KeySelectingStorage
from torchrl_has.data.transitions import TransitionBuilder, option_run_lengths, switch_rate

__all__ = ["GoalRelabelBuffer", "KeySelectingStorage", "TransitionBuilder", "her_ratio", "option_run_lengths", "switch_rate"]
