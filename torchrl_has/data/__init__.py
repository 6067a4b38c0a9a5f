from torchrl_has.data.transitions import TransitionBuilder, option_run_lengths, switch_rate

__all__ = ["TransitionBuilder", "option_run_lengths", "switch_rate"]
