# Usage: python3 assets/figures/studies/safety_clearance.py DIR OUT.png, with DIR/out_safety,
# DIR/out_safety_swap16 and DIR/out_safety_crossing the three studies' --out folders (needs Pillow).
# Draws assets/figures/studies/safety_clearance.png from the three safety studies' runs.csv:
# the smallest clearance between robots over every step, each run a dot, per law and plant.
import csv, sys
from PIL import Image, ImageDraw, ImageFont
studies = [("safety", "antipodal swap, 8 robots"), ("safety_swap16", "antipodal swap, 16 robots"), ("safety_crossing", "head-on crossing, 2 × 3 robots")]
laws = [("soft","none","soft"),("soft","cbf","soft + CBF"),("barrier","none","barrier"),("barrier","cbf","barrier + CBF")]
plants = ["ideal","physics","kinematic"]
W,H = 1800, 620
img = Image.new("RGB",(W,H),"white"); d = ImageDraw.Draw(img)
try:
    font = ImageFont.truetype("DejaVuSans.ttf", 18); small = ImageFont.truetype("DejaVuSans.ttf", 15); big = ImageFont.truetype("DejaVuSans.ttf", 22)
except Exception:
    font = small = big = ImageFont.load_default()
ymin, ymax = -0.21, 0.2
pw = (W-120)//3
top, bot = 80, H-110
def Y(v): return bot - (v-ymin)/(ymax-ymin)*(bot-top)
d.text((W//2, 20), "Smallest clearance between robots over every step, each run a dot (mass ×1 filled, ×2 open)", fill="black", font=big, anchor="mt")
cols = {"ideal": (31,119,180), "physics": (214,39,40), "kinematic": (44,160,44)}
for si,(st,title) in enumerate(studies):
    try:
        rows = list(csv.DictReader(open(f"{sys.argv[1]}/out_{st}/runs.csv")))
    except FileNotFoundError:
        continue
    x0 = 90 + si*pw; x1 = x0 + pw - 30
    d.rectangle([x0,top,x1,bot], outline="black")
    d.text(((x0+x1)//2, top-28), title, fill="black", font=font, anchor="mt")
    for t in [-0.2,-0.15,-0.1,-0.05,0,0.05,0.1,0.15,0.2]:
        y=Y(t); d.line([x0-5,y,x0,y],fill="black")
        if si==0: d.text((x0-8,y), f"{t:g}", fill="black", font=small, anchor="rm")
        d.line([x0,y,x1,y], fill=(235,235,235))
    d.line([x0,Y(0),x1,Y(0)], fill=(90,90,90), width=2)
    d.line([x0,Y(0.02),x1,Y(0.02)], fill=(140,140,140), width=1)
    d.text((x1-4,Y(0)-4), "contact", fill=(90,90,90), font=small, anchor="rb")
    d.text((x1-4,Y(0.02)-4), "D (2 cm margin)", fill=(120,120,120), font=small, anchor="rb")
    gw = (x1-x0)/len(laws)
    for li,(pot,fil,lab) in enumerate(laws):
        cx = x0 + gw*(li+0.5)
        d.text((cx, bot+10), lab, fill="black", font=small, anchor="mt")
        for pi,pl in enumerate(plants):
            px = cx + (pi-1)*gw*0.3
            vals = [(float(r["min_clearance_every_step_m"]), r["mass_factor"]) for r in rows if r["potential"]==pot and r["filter"]==fil and r["plant"]==pl and r["status"]=="ok"]
            for k,(v,m) in enumerate(vals):
                jx = px + ((k*7)%11-5)*1.6 + (4 if m=="2" else -4)
                y = Y(max(ymin,min(ymax,v)))
                if m=="1": d.ellipse([jx-4,y-4,jx+4,y+4], fill=cols[pl])
                else: d.ellipse([jx-4,y-4,jx+4,y+4], outline=cols[pl], width=2)
d.text((30,(top+bot)//2), "m", fill="black", font=font, anchor="mm")
ly = H-50
for pi,pl in enumerate(plants):
    lx = W//2 - 300 + pi*230
    d.ellipse([lx-6,ly-6,lx+6,ly+6], fill=cols[pl]); d.text((lx+14,ly), f"{pl} plant", fill="black", font=font, anchor="lm")
img.save(sys.argv[2])
