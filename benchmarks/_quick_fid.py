import sys, statistics, time
from app.domain.params import BASELINE
from app.domain.warehouse import Warehouse
from app.policies.registry import make_policy
from sim_client.orders_io import read_orders
from sim_client.fleet import load_fleets
from sim_client.simulator import simulate_day
wh=Warehouse.from_scenario(BASELINE)
base='../shared/data/authors-baseline/'
days=read_orders(base+'orders.csv', wh); fleets=load_fleets(base+'initial_fleet.json', wh)
n=int(sys.argv[2]); pol=sys.argv[1]
kw={}
if len(sys.argv)>3: kw={'hold_reward':sys.argv[3]}
res=[]
t=time.time()
for d in range(n):
    r=simulate_day(wh, make_policy(pol, **kw), days[d], fleets[d], day=d); res.append(r)
print(pol, kw, 'filled', statistics.fmean(r.filled for r in res), 'accepted', statistics.fmean(r.accepted for r in res), 'seen', statistics.fmean(r.seen for r in res), 'batt', statistics.fmean(r.mean_agv_battery for r in res), 'deliv', statistics.fmean(r.mean_delivery_minutes for r in res), 'safety', sum(r.safety_charges for r in res), 'late', statistics.fmean(r.late for r in res), 'onboard', statistics.fmean(r.on_board_at_end for r in res), time.time()-t)
