"""
Your own time-costly problem
============================

A test.
"""
import twostage as ts

res = ts.solve("thesis-ch4")
print(res)
fig = res.plot()
