from torchrl_has.transforms.scheduler import OptionScheduler

__all__ = ["OptionScheduler"]
