import numpy as np, json, sys, glob
from scipy.spatial.transform import Rotation as R
def stats(f):
    d=np.load(f)
    q,v,u,t=d["qpos"],d["qvel"],d["ctrl"],d["time"]
    jn=list(d["joint_names"]); an=list(d["actuator_names"])
    # root free: qpos 0..6 (pos, quat wxyz), qvel 0..5 (lin world, ang local)
    quat=q[:,3:7][:,[1,2,3,0]]
    rot=R.from_quat(quat)
    vb=rot.inv().apply(v[:,0:3])   # body-frame linear velocity
    # joints order in qvel after 6: steer_fl, spin_fl, steer_fr, spin_fr, spin_rl, spin_rr
    w_rl, w_rr = v[:,6+4], v[:,6+5]
    slip = 0.05*0.5*(w_rl+w_rr) - vb[:,0]
    cmd=u[:,0]; tau=np.clip(0.00333*(cmd-w_rl),-0.5,0.5)
    lat=np.abs(vb[:,1])
    return dict(vmax=np.abs(vb[:,0]).max(), vrev=(vb[:,0]<-0.05).mean(), slip_gt_0p2=(np.abs(slip)>0.2).mean(),
                lat_gt_0p1=(lat>0.1).mean(), tau_sat=(np.abs(0.00333*(cmd-w_rl))>0.5).mean(), taumax=np.abs(tau).max(),
                yawmax=np.abs(v[:,5]).max())
for f in sorted(glob.glob(sys.argv[1]+"/cases/*/log.npz"))[:6]:
    s=stats(f); print(f.split("/")[-2], {k:round(float(x),3) for k,x in s.items()})
