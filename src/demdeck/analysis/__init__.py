"""What a run or a study means: response quantities, the report, the speed/accuracy trade, verification.
"""
