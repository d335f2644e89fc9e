"""markerbench.scoring"""
