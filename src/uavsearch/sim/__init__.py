"""The evaluation side of the paper, kept apart from the pure core: scenes with their ground truth
(`scenes`), the evaluation layer (`metrics`) and the lockstep reference simulator (`lockstep`).
These are the only modules that read ground truth; the core (`uavsearch.brain` and below) never
imports them.
"""
