"""The style and the script of the report in the browser (:mod:`rpc.campaigns.html_report`),
inline in every report: no network, no library.

The script reads the data of ``<script id="rpc-data">``, builds each run's section and draws
its plots on canvases: time traces as a min/max envelope per pixel when there are more samples
than pixels; drag across a plot to zoom its x axis (the time plots of a run zoom together),
double-click to reset.  When every plot is drawn it writes ``rendered N of M plots, E errors``
into ``<div id="status">`` (a script error anywhere counts, ``window.onerror``): the browser test
reads it.
"""

CSS = r"""
*{box-sizing:border-box}
body{font:14px/1.4 system-ui,-apple-system,"Segoe UI",Roboto,sans-serif;margin:0;color:#1b1f24;background:#f6f7f9}
header{background:#1f2a37;color:#fff;padding:10px 18px;display:flex;justify-content:space-between;align-items:center}
header h1{font-size:18px;margin:0;font-weight:600}
#status{font:12px monospace;padding:2px 8px;border-radius:4px;background:#38465a}
#status.bad{background:#b42318}
main{padding:10px 18px 40px}
section.run{background:#fff;border:1px solid #d8dde3;border-radius:8px;margin:12px 0;padding:12px 16px}
h2{font-size:17px;margin:2px 0 8px}
h3{font-size:15px;margin:18px 0 6px;border-bottom:1px solid #e4e7eb;padding-bottom:3px}
.verdict{font-size:18px;font-weight:600;padding:8px 12px;border-radius:6px;margin:6px 0 10px}
.verdict.ok{background:#e3f6e8;color:#0b6b2b;border:1px solid #9fd9b0}
.verdict.bad{background:#fdecea;color:#9b1c1c;border:1px solid #f3b1aa}
.verdict small{display:block;font-size:13px;font-weight:400;color:#333;margin-top:2px}
.top{display:flex;flex-wrap:wrap;gap:14px;align-items:flex-start}
table{border-collapse:collapse;font-size:13px}
td,th{padding:3px 8px;border-bottom:1px solid #e9ecef;text-align:right;white-space:nowrap}
th{background:#f1f3f5;font-weight:600}
td.l,th.l{text-align:left}
table.facts td{text-align:left}
table.facts td:first-child{color:#555}
td.good{background:#e3f6e8}
td.poor{background:#fdecea;font-weight:600}
td.mid{background:#fff6db}
a.zoom{color:#175cd3;cursor:pointer;text-decoration:underline}
.grid{display:grid;grid-template-columns:repeat(auto-fill,minmax(440px,1fr));gap:10px}
.plot{border:1px solid #e4e7eb;border-radius:6px;padding:4px 6px 2px;background:#fff}
.plot h4{margin:0 0 2px;font-size:13px;font-weight:600}
.plot canvas{width:100%;display:block;cursor:crosshair}
.legend{font-size:12px;color:#333}
.legend span{margin-right:10px;white-space:nowrap}
.legend i{display:inline-block;width:14px;height:3px;vertical-align:middle;margin-right:3px}
.controls{margin:4px 0 8px;font-size:13px}
.controls button{margin:0 2px 2px 0;padding:2px 8px;border:1px solid #b8c0ca;background:#fff;border-radius:4px;cursor:pointer}
.controls button.on{background:#1f2a37;color:#fff;border-color:#1f2a37}
.note{color:#555;font-size:12px;margin:2px 0 6px}
.yes{color:#0b6b2b;font-weight:600}
.no{color:#b42318;font-weight:600}
"""

SCRIPT = r"""
(function(){
"use strict";
var errors=0, msgs=[], plots=[], drawn=0, ready=false;
function status(){
  var s=document.getElementById("status");
  s.textContent="rendered "+drawn+" of "+plots.length+" plots, "+errors+" errors"+(msgs.length?": "+msgs.slice(0,3).join("; "):"");
  s.className=errors?"bad":"ok";
}
window.onerror=function(m,src,line){errors++;msgs.push(String(m)+" (line "+line+")");status();};
var D=JSON.parse(document.getElementById("rpc-data").textContent);
var PAL=["#1f77b4","#d62728","#2ca02c","#9467bd","#ff7f0e","#17becf","#8c564b","#e377c2","#7f7f7f","#bcbd22"];
function chColor(j){return PAL[j%PAL.length];}
function driveColor(i,n){ // early drives light, late drives dark: a blue-to-orange ramp
  var t=n>1?i/(n-1):1; var r=Math.round(70+t*160), g=Math.round(130-t*40), b=Math.round(200-t*170);
  return "rgb("+r+","+g+","+b+")";}
function el(tag,attrs,kids){var e=document.createElement(tag);
  if(attrs)for(var k in attrs){if(k==="text")e.textContent=attrs[k];else if(k==="html")e.innerHTML=attrs[k];else e.setAttribute(k,attrs[k]);}
  (kids||[]).forEach(function(c){if(c!=null)e.appendChild(typeof c==="string"?document.createTextNode(c):c);});return e;}
function fmt(v,d){if(v==null||!isFinite(v))return "–";d=d==null?2:d;var a=Math.abs(v);
  if(a!==0&&(a<Math.pow(10,-d)||a>=1e6))return v.toExponential(2);return v.toFixed(d);}
function sig(v){if(v==null||!isFinite(v))return "–";var a=Math.abs(v);if(a===0)return "0";
  if(a<1e-3||a>=1e5)return v.toExponential(2);return String(+v.toPrecision(3));}
// --- traces -----------------------------------------------------------------------------------
function decode(tr){if(tr._v)return tr._v;var bin=atob(tr.b),n=bin.length>>1,buf=new ArrayBuffer(bin.length),u=new Uint8Array(buf);
  for(var i=0;i<bin.length;i++)u[i]=bin.charCodeAt(i);var dv=new DataView(buf),v=new Float32Array(n);
  for(i=0;i<n;i++)v[i]=dv.getInt16(2*i,true)*tr.s;tr._v=v;return v;}
function diffTrace(a,b){var key="_d";if(a[key]&&a[key].b===b)return a[key].t;var va=decode(a),vb=decode(b),n=Math.min(va.length,vb.length),v=new Float32Array(n);
  for(var i=0;i<n;i++)v[i]=va[i]-vb[i];var t={t0:a.t0,dt:a.dt,env:a.env,_v:v};a[key]={b:b,t:t};return t;}
// --- axes -------------------------------------------------------------------------------------
function niceTicks(a,b,n){if(!(b>a)){b=a+1;}var span=b-a,step=Math.pow(10,Math.floor(Math.log10(span/n))),err=span/n/step;
  if(err>=7.5)step*=10;else if(err>=3.5)step*=5;else if(err>=1.5)step*=2;var t=[],x=Math.ceil(a/step)*step;
  for(;x<=b+step*1e-9;x+=step)t.push(Math.abs(x)<step*1e-9?0:x);return t;}
function logTicks(a,b,n){var t=[],lo=Math.floor(Math.log10(a)),hi=Math.ceil(Math.log10(b)),mult=(hi-lo)<=2?[1,2,5]:[1],step=Math.max(1,Math.ceil((hi-lo)/Math.max(2,n||6)));
  for(var e=lo;e<=hi;e+=step)mult.forEach(function(m){var v=m*Math.pow(10,e);if(v>=a*0.999&&v<=b*1.001)t.push(v);});return t;}
function Plot(parent,o){this.o=o;var w=el("div",{"class":"plot"});if(o.title)w.appendChild(el("h4",{text:o.title}));
  this.c=el("canvas");this.c.style.height=(o.height||210)+"px";w.appendChild(this.c);
  if(o.legend&&o.legend.length){var lg=el("div",{"class":"legend"});o.legend.forEach(function(it){
    lg.appendChild(el("span",null,[el("i",{style:"background:"+it.color+(it.dash?";height:2px;border-top:1px dashed "+it.color:"")}),it.label]));});w.appendChild(lg);}
  if(o.note)w.appendChild(el("div",{"class":"note",text:o.note}));
  parent.appendChild(w);this.view=null;plots.push(this);this.wire();}
Plot.prototype.px=function(){var r=this.c.getBoundingClientRect();return {w:Math.max(200,r.width),h:Math.max(80,r.height)};};
Plot.prototype.xrange=function(){var o=this.o,lo=Infinity,hi=-Infinity;
  (o.series||[]).forEach(function(s){if(s.hidden)return;if(s.tr){var n=decode(s.tr).length;lo=Math.min(lo,s.tr.t0);hi=Math.max(hi,s.tr.t0+(n-1)*s.tr.dt);}
    else if(s.x){s.x.forEach(function(v){if(v!=null&&(!o.xlog||v>0)){lo=Math.min(lo,v);hi=Math.max(hi,v);}});}});
  if(o.bars){lo=-0.5;hi=o.groups.length-0.5;}
  if(o.xfix){lo=o.xfix[0];hi=o.xfix[1];}
  if(!isFinite(lo)){lo=0;hi=1;}if(hi<=lo)hi=lo+(o.xlog?lo*10:1);return [lo,hi];};
Plot.prototype.each=function(s,x0,x1,W,cb){ // visible samples of a trace, min/max per pixel when dense
  var v=decode(s.tr),t0=s.tr.t0,dt=s.tr.dt,n=v.length,i0=Math.max(0,Math.floor((x0-t0)/dt)-1),i1=Math.min(n-1,Math.ceil((x1-t0)/dt)+1);
  if(i1<i0)return;if((i1-i0)>2*W){var per=(i1-i0)/W;for(var p=0;p<W;p++){var a=i0+Math.floor(p*per),b=Math.min(i1,i0+Math.floor((p+1)*per));
      var mn=Infinity,mx=-Infinity;for(var i=a;i<=b;i++){var y=v[i];if(y<mn)mn=y;if(y>mx)mx=y;}cb(t0+(a+b)/2*dt,mn,mx,true);}}
  else for(var i=i0;i<=i1;i++)cb(t0+i*dt,v[i],v[i],false);};
Plot.prototype.yrange=function(x0,x1,W){var o=this.o,lo=Infinity,hi=-Infinity,self=this;
  function take(y){if(y==null||!isFinite(y)||(o.ylog&&y<=0))return;if(y<lo)lo=y;if(y>hi)hi=y;}
  (o.series||[]).forEach(function(s){if(s.hidden)return;if(s.tr)self.each(s,x0,x1,W,function(x,a,b){take(a);take(b);});
    else s.y.forEach(function(y,i){var x=s.x[i];if(x>=x0-1e-12&&x<=x1+1e-12)take(y);});});
  if(o.bars)o.bars.forEach(function(b){b.values.forEach(take);});
  (o.hlines||[]).forEach(function(h){if(h.fit)take(h.y);});
  if(o.yfix){lo=o.yfix[0];hi=o.yfix[1];}
  if(o.ylog&&o.yfloor&&isFinite(hi))lo=Math.max(lo,hi*o.yfloor);
  if(!isFinite(lo)){lo=o.ylog?0.1:0;hi=o.ylog?10:1;}
  if(o.ylog){if(hi<=lo){lo/=2;hi*=2;}var r=Math.log10(hi/lo)*0.06;return [lo/Math.pow(10,r),hi*Math.pow(10,r)];}
  if(o.yzero){lo=Math.min(lo,0);hi=Math.max(hi,0);}
  if(hi<=lo){var d=Math.abs(lo)*0.1||1;lo-=d;hi+=d;}var m=(hi-lo)*0.06;return [lo-m,hi+m];};
Plot.prototype.draw=function(){try{this._draw();if(!this.done){this.done=true;drawn++;}}catch(e){errors++;msgs.push((this.o.title||"plot")+": "+e.message);}if(ready)status();};
Plot.prototype._draw=function(){var o=this.o,c=this.c,sz=this.px(),dpr=window.devicePixelRatio||1;
  c.width=Math.round(sz.w*dpr);c.height=Math.round(sz.h*dpr);var g=c.getContext("2d");g.setTransform(dpr,0,0,dpr,0,0);
  var L=64,R=10,T=8,B=32,W=sz.w-L-R,H=sz.h-T-B;g.clearRect(0,0,sz.w,sz.h);
  var xr=this.view||this.xrange(),x0=xr[0],x1=xr[1],yr=this.yrange(x0,x1,W),y0=yr[0],y1=yr[1];
  var lx=function(v){return o.xlog?Math.log10(v):v;},ly=function(v){return o.ylog?Math.log10(Math.max(v,1e-300)):v;};
  var X=function(v){return L+(lx(v)-lx(x0))/(lx(x1)-lx(x0))*W;},Y=function(v){return T+H-(ly(v)-ly(y0))/(ly(y1)-ly(y0))*H;};
  this.geo={L:L,W:W,x0:x0,x1:x1,xlog:o.xlog};
  g.font="11px system-ui,sans-serif";g.strokeStyle="#e6e9ed";g.fillStyle="#444";g.lineWidth=1;
  var xt=o.bars?[]:(o.xlog?logTicks(x0,x1,Math.floor(W/50)):niceTicks(x0,x1,Math.max(3,Math.floor(W/80)))),yt=o.ylog?logTicks(y0,y1,Math.floor(H/28)):niceTicks(y0,y1,Math.max(3,Math.floor(H/40)));
  if(o.xint)xt=xt.filter(function(v){return Math.abs(v-Math.round(v))<1e-9;});
  g.textAlign="center";g.textBaseline="top";xt.forEach(function(v){var x=X(v);g.beginPath();g.moveTo(x,T);g.lineTo(x,T+H);g.stroke();g.fillText(sig(v),x,T+H+3);});
  g.textAlign="right";g.textBaseline="middle";yt.forEach(function(v){var y=Y(v);g.beginPath();g.moveTo(L,y);g.lineTo(L+W,y);g.stroke();g.fillText(sig(v),L-4,y);});
  if(o.xlabel){g.textAlign="right";g.textBaseline="bottom";g.fillText(o.xlabel,L+W,sz.h-1);}
  if(o.ylabel){g.save();g.translate(11,T+H/2);g.rotate(-Math.PI/2);g.textAlign="center";g.textBaseline="middle";g.fillText(o.ylabel,0,0);g.restore();}
  g.save();g.beginPath();g.rect(L,T,W,H);g.clip();
  (o.shade||[]).forEach(function(s){var a=X(Math.max(s[0],x0)),b=X(Math.min(s[1],x1));if(b>a){g.fillStyle="rgba(120,130,140,0.13)";g.fillRect(a,T,b-a,H);}});
  (o.vlines||[]).forEach(function(h){g.strokeStyle=h.color||"#888";g.setLineDash(h.dash||[4,3]);g.beginPath();g.moveTo(X(h.x),T);g.lineTo(X(h.x),T+H);g.stroke();g.setLineDash([]);});
  (o.hlines||[]).forEach(function(h){if(o.ylog&&h.y<=0)return;g.strokeStyle=h.color||"#888";g.lineWidth=h.width||1;g.setLineDash(h.dash||[5,4]);g.beginPath();g.moveTo(L,Y(h.y));g.lineTo(L+W,Y(h.y));g.stroke();g.setLineDash([]);
    if(h.label){g.fillStyle=h.color||"#666";g.textAlign="left";g.textBaseline="bottom";g.fillText(h.label,L+4,Y(h.y)-1);}});
  if(o.bars){var ng=o.groups.length,nb=o.bars.length,gw=W/ng,bw=Math.max(1,gw*0.8/nb),base=o.ylog?Math.max(y0,1e-300):Math.max(y0,Math.min(0,y1));
    o.bars.forEach(function(b,i){g.fillStyle=b.color;b.values.forEach(function(v,j){if(v==null||!isFinite(v)||(o.ylog&&v<=0))return;var x=L+j*gw+gw*0.1+i*bw,ya=Y(v),yb=Y(base);g.fillRect(x,Math.min(ya,yb),Math.max(1,bw-1),Math.abs(yb-ya));});});
    g.restore();g.fillStyle="#333";g.textAlign="center";g.textBaseline="top";o.groups.forEach(function(n,j){g.fillText(n,L+(j+0.5)*gw,T+H+3);});}
  else{var self=this;(o.series||[]).forEach(function(s){if(s.hidden)return;g.strokeStyle=s.color;g.fillStyle=s.color;g.lineWidth=s.width||1.2;g.setLineDash(s.dash||[]);g.beginPath();var first=true;
      if(s.tr){self.each(s,x0,x1,W,function(x,a,b,dense){var px=X(x);if(first){g.moveTo(px,Y(a));first=false;}else g.lineTo(px,Y(a));if(dense&&b!==a)g.lineTo(px,Y(b));});g.stroke();}
      else{s.x.forEach(function(x,i){var y=s.y[i];if(y==null||!isFinite(y)||(o.ylog&&y<=0)||(o.xlog&&x<=0)){first=true;return;}if(first){g.moveTo(X(x),Y(y));first=false;}else g.lineTo(X(x),Y(y));});g.stroke();g.setLineDash([]);
        if(s.marker)s.x.forEach(function(x,i){var y=s.y[i];if(y==null||!isFinite(y)||(o.ylog&&y<=0))return;var hollow=s.hollow&&s.hollow[i];g.beginPath();g.arc(X(x),Y(y),3,0,2*Math.PI);if(hollow){g.fillStyle="#fff";g.fill();g.stroke();g.fillStyle=s.color;}else g.fill();});}
      g.setLineDash([]);});g.restore();}
  g.strokeStyle="#9aa4ae";g.lineWidth=1;g.strokeRect(L,T,W,H);
  if(this.sel){g.fillStyle="rgba(23,92,211,0.15)";g.fillRect(Math.min(this.sel[0],this.sel[1]),T,Math.abs(this.sel[1]-this.sel[0]),H);}};
Plot.prototype.toX=function(px){var g=this.geo,f=(px-g.L)/g.W;if(g.xlog)return Math.pow(10,Math.log10(g.x0)+f*(Math.log10(g.x1)-Math.log10(g.x0)));return g.x0+f*(g.x1-g.x0);};
Plot.prototype.peers=function(){var grp=this.o.group;return grp?plots.filter(function(p){return p.o.group===grp;}):[this];};
Plot.prototype.setView=function(v){this.peers().forEach(function(p){p.view=v;p.draw();});};
Plot.prototype.wire=function(){var self=this,c=this.c,down=null;if(this.o.bars)return;
  function pos(e){var r=c.getBoundingClientRect();return e.clientX-r.left;}
  c.addEventListener("mousedown",function(e){down=pos(e);self.sel=[down,down];e.preventDefault();});
  c.addEventListener("mousemove",function(e){if(down==null)return;self.sel=[down,pos(e)];self.draw();});
  window.addEventListener("mouseup",function(e){if(down==null)return;var a=down,b=pos(e);down=null;self.sel=null;
    if(Math.abs(b-a)>4){var xa=self.toX(Math.min(a,b)),xb=self.toX(Math.max(a,b));self.setView([xa,xb]);}else self.draw();});
  c.addEventListener("dblclick",function(){self.setView(null);});};
// --- the sections ------------------------------------------------------------------------------
function table(head,rows,cls){var t=el("table",cls?{"class":cls}:null),tr=el("tr");head.forEach(function(h,i){tr.appendChild(el("th",{"class":i?"":"l",html:h}));});t.appendChild(tr);
  rows.forEach(function(r){var row=el("tr");r.forEach(function(c,i){var td=el("td",{"class":(i?"":"l ")+(c&&c.cls||"")});if(c&&c.node)td.appendChild(c.node);else td.innerHTML=(c&&c.html!=null)?c.html:(c==null?"–":String(c));row.appendChild(td);});t.appendChild(row);});return t;}
function rec(run,k){for(var i=0;i<run.records.length;i++)if(run.records[i].iteration===k)return run.records[i];return null;}
function esc(s){return String(s==null?"":s).replace(/[&<>"]/g,function(c){return {"&":"&amp;","<":"&lt;",">":"&gt;","\"":"&quot;"}[c];});}
function verdict(run){var h=run.head,recs=run.records,last=recs.length?recs[recs.length-1]:null,res=h.result!=null?rec(run,h.result):last,worst=null,wv=-Infinity;
  if(res)run.channels.forEach(function(c){var v=res.error_pct[c];if(v!=null&&v>wv){wv=v;worst=c;}});
  var tol=h.tol_pct,txt,sub;
  var acc=res&&res.acceptance?Object.keys(res.acceptance):null;
  if(h.converged)txt="Converged on drive "+(res?res.iteration:"?")+" of "+recs.length+": "+(acc?"all "+acc.length+" acceptance criteria hold; worst channel "+worst+" "+fmt(wv)+" % rms":"worst channel "+worst+" "+fmt(wv)+" % rms ≤ "+tol+" %");
  else if(acc&&recs.length)txt="NOT converged after "+recs.length+" drive"+(recs.length>1?"s":"")+": on drive "+res.iteration+" "+(function(f){return f.join(", ")+(f.length>1?" fail":" fails");})(acc.filter(function(k){return !res.acceptance[k].holds;}))+"; worst channel "+worst+" "+fmt(wv)+" % rms";
  else if(!recs.length)txt="No drive played"+(h.message?": "+h.message:"");
  else txt="NOT converged after "+recs.length+" drive"+(recs.length>1?"s":"")+": best drive "+(res?res.iteration:"?")+", worst channel "+worst+" "+fmt(wv)+" % rms > "+tol+" %";
  sub=h.message||"";if(h.last_to_hold)sub+=(sub?" · ":"")+"last criterion to hold: "+esc(h.last_to_hold)+(h.held_from&&h.held_from[h.last_to_hold]!=null?" (from drive "+h.held_from[h.last_to_hold]+")":"");
  var d=el("div",{"class":"verdict "+(h.converged?"ok":"bad"),text:txt});if(sub)d.appendChild(el("small",{text:sub}));return {node:d,res:res};}
function facts(run){var h=run.head;function row(k,v){return [k,{html:esc(v==null||v===""?"–":v)}];}
  return table(["run",esc(h.file)],[row("rig",h.rig||"(not recorded)"),row("controller",h.controller),row("law",h.method),
    row("vehicle",h.vehicle?(h.vehicle+(h.vehicle_title&&h.vehicle_title!==h.vehicle?" ("+h.vehicle_title+")":"")):"(not recorded)"),
    row("target",(h.target||"–")+" · "+fmt(h.target_s,1)+" s"),row("tolerance",h.tol_pct+" % rms, band "+h.band_hz[0]+"–"+h.band_hz[1]+" Hz, taper "+h.taper_s+" s"),
    row("drives played",h.drives_played+(h.result!=null?" (result: drive "+h.result+")":"")),row("status",h.converged?"converged":(h.limits_ok===false?"stopped at a limit":"not converged"))],"facts");}
function cls(v,tol){if(v==null)return "";return v<=tol?"good":(v<=2*tol?"mid":"poor");}
function dcls(v){if(v==null)return "";return (v>=0.8&&v<=1.25)?"good":((v>=0.5&&v<=2)?"mid":"poor");}
function summary(run,res,zoomTo){var tol=run.head.tol_pct;if(!res)return el("div");
  var rows=run.channels.map(function(c,j){var d=res.damage_ratio&&res.damage_ratio[c]||{},w=run.where[c]||{};
    var a=el("a",{"class":"zoom",text:w.t_s!=null?"t = "+fmt(w.t_s,1)+" s":"–"});if(w.t_s!=null)a.addEventListener("click",function(){zoomTo(w.t_s-2,w.t_s+2);});
    return [{html:"<b style='color:"+chColor(j)+"'>■</b> "+esc(c)},{html:fmt(res.error_pct[c]),cls:cls(res.error_pct[c],tol)},fmt(res.psd_error_pct[c]),fmt(res.peak_error_pct[c]),
      {html:fmt(d.m3)+" / "+fmt(d.m5)+" / "+fmt(d.m8),cls:dcls(d.m5)},fmt(res.trac&&res.trac[c],4),{node:a},w.f_hz!=null?fmt(w.f_hz,2)+" Hz":"–"];});
  return table(["drive "+res.iteration+": channel","rms error %","PSD error %","peak error %","damage ratio m3/m5/m8","TRAC","error largest (1 s rms)","PSD error largest at"],rows);}
function criteria(run,grid){var ks=run.records.map(function(r){return r.iteration;}),tol=run.head.tol_pct;
  function per(key,sub){return run.channels.map(function(c,j){return {x:ks,y:run.records.map(function(r){var v=r[key]&&r[key][c];return sub?(v&&v[sub]):v;}),color:chColor(j),width:1.6,marker:true,
    hollow:run.records.map(function(r){return r.accepted===false;})};});}
  var leg=run.channels.map(function(c,j){return {label:c,color:chColor(j)};});
  new Plot(grid,{title:"rms error % (in band, test part)",series:per("error_pct"),ylog:true,xint:true,xlabel:"drive",ylabel:"%",hlines:[{y:tol,color:"#0b6b2b",label:"tolerance "+tol+" %",fit:true}],legend:leg,
    note:"hollow marker: a drive the improved law rejected"});
  new Plot(grid,{title:"PSD error %",series:per("psd_error_pct"),ylog:true,xint:true,xlabel:"drive",ylabel:"%"});
  new Plot(grid,{title:"peak error % (peak |response| − peak |target|)",series:per("peak_error_pct"),yzero:true,xint:true,xlabel:"drive",ylabel:"%",hlines:[{y:0,color:"#666"}]});
  new Plot(grid,{title:"pseudo-damage ratio m = 5 (response / target)",series:per("damage_ratio","m5"),ylog:true,xint:true,xlabel:"drive",ylabel:"ratio",
    hlines:[{y:1,color:"#666",fit:true},{y:0.8,color:"#bbb",dash:[2,3]},{y:1.25,color:"#bbb",dash:[2,3],label:"0.8–1.25"}]});
  if(run.records.some(function(r){return r.trac;}))new Plot(grid,{title:"TRAC (1 = the target's waveform)",series:per("trac"),xint:true,xlabel:"drive",ylabel:"TRAC",hlines:[{y:1,color:"#666",fit:true}]});}
function acceptance(run,box){var recs=run.records.filter(function(r){return r.acceptance;});if(!recs.length)return;
  var last=recs[recs.length-1].acceptance,crit=Object.keys(last),hf=run.head.held_from||{};box.appendChild(el("h3",{text:"Acceptance per criterion"}));
  function lim(a){if(a.limit==null)return "";return a.unit==="ratio"&&a.limit.length?" "+a.limit[0]+"–"+a.limit[1]:" ≤ "+a.limit+" %";}
  box.appendChild(table(["drive"].concat(crit.map(function(k){return esc(k)+esc(lim(last[k]))+"<br><small>"+(hf[k]!=null?"holds from drive "+hf[k]:"does not hold on the last drive")+"</small>";})),
    recs.map(function(r){return [r.iteration].concat(crit.map(function(k){var a=r.acceptance[k]||{};
    return {html:(a.holds?"<span class=yes>holds</span>":"<span class=no>fails</span>")+" "+fmt(a.worst,a.unit==="ratio"?3:2)+(a.unit==="ratio"?"":" %")+(a.channel?" <small>"+esc(a.channel)+"</small>":""),cls:a.holds?"good":"poor"};}));})));}
function timePlots(run,box,ri){var t=run.time,its=run.iterations,grp="time"+ri,show=run.head.shown;if(!its.length){box.appendChild(el("p",{text:"The file keeps no responses."}));return function(){};}
  var ctl=el("div",{"class":"controls"}),ps=[],errMode=false,cur=show!=null?show:its[its.length-1];ctl.appendChild(document.createTextNode("drive: "));
  var btns={};its.forEach(function(k){var b=el("button",{text:String(k)+(k===run.head.result?" (result)":"")});b.addEventListener("click",function(){cur=k;update();});btns[k]=b;ctl.appendChild(b);});
  function errOf(k,j){if(!t.envelope)return diffTrace(t.drives[String(k)][j],t.target[j]);return (k===show&&t.error)?t.error[j]:null;}
  var eb=el("button",{text:"error only"});eb.addEventListener("click",function(){if(errOf(cur,0)){errMode=!errMode;update();}});
  ctl.appendChild(document.createTextNode("  "));ctl.appendChild(eb);box.appendChild(ctl);
  box.appendChild(el("div",{"class":"note",text:"In the control band, as the error is measured; grey: the lead-in and lead-out (the error is measured between). Drag across a plot to zoom (all channels), double-click to reset."+(t.envelope?" Traces are min/max envelopes of buckets of samples (a long record or many drives); the error is embedded for the result's drive.":"")}));
  var grid=el("div",{"class":"grid"});box.appendChild(grid);var span=t.span_s,shade=[[-1e9,t.window_s[0]],[t.window_s[1],1e9]];
  run.channels.forEach(function(c,j){ps.push(new Plot(grid,{title:c,group:grp,xlabel:"s",ylabel:run.units[j],shade:shade,height:200,
    series:[],
    legend:[{label:"target",color:"#111"},{label:"response of the drive shown",color:chColor(j)},{label:"error (response − target)"+(t.envelope?", result's drive":""),color:"#f28e00"}]}));});
  function update(){var has=!!errOf(cur,0);if(!has)errMode=false;eb.disabled=!has;eb.title=has?"":"traces are min/max envelopes: the error is embedded for the result's drive only";
    its.forEach(function(k){btns[k].className=k===cur?"on":"";});eb.className=errMode?"on":"";
    ps.forEach(function(p,j){var r=t.drives[String(cur)][j],tg=t.target[j],er=errOf(cur,j);p.o.series=errMode?[{tr:er,color:"#b42318",width:1}]:[{tr:r,color:chColor(j),width:1.6},{tr:tg,color:"#111",width:0.9}].concat(er?[{tr:er,color:"#f28e00",width:0.9}]:[]);
      p.c.parentNode.querySelector("h4").textContent=run.channels[j]+" · drive "+cur+(errMode?" · error":"");p.draw();});}
  update();return function(a,b){ps[0].setView([a,b]);ps[0].c.scrollIntoView({behavior:"smooth",block:"center"});};}
function psdPlots(run,grid){var p=run.psd,its=run.iterations;run.channels.forEach(function(c,j){var ser=[];
  its.forEach(function(k,i){ser.push({x:p.f,y:p.drives[String(k)][j],color:driveColor(i,its.length),width:k===run.head.result?2:1});});ser.push({x:p.f,y:p.target[j],color:"#111",width:1.6});
  new Plot(grid,{title:c+" · PSD",series:ser,xlog:true,ylog:true,yfloor:1e-5,xlabel:"Hz",ylabel:"("+run.units[j]+")²/Hz",
    legend:[{label:"target",color:"#111"}].concat(its.map(function(k,i){return {label:"drive "+k,color:driveColor(i,its.length)};}))});});}
function damagePlots(run,grid){var ks=run.records.map(function(r){return r.iteration;});
  ["m3","m5","m8"].forEach(function(m){new Plot(grid,{title:"pseudo-damage ratio "+m+" per channel (bars: drives)",bars:run.records.map(function(r,i){return {color:driveColor(i,ks.length),values:run.channels.map(function(c){var d=r.damage_ratio&&r.damage_ratio[c];return d?d[m]:null;})};}),
    groups:run.channels,ylog:true,hlines:[{y:1,color:"#111",fit:true},{y:0.8,color:"#999",dash:[2,3],fit:true},{y:1.25,color:"#999",dash:[2,3],fit:true}],ylabel:"response / target",height:190,
    legend:ks.map(function(k,i){return {label:"drive "+k,color:driveColor(i,ks.length)};})});});
  run.channels.forEach(function(c,j){var rf=run.rainflow[c];if(!rf)return;new Plot(grid,{title:c+" · rainflow range exceedance",xlog:true,xlabel:"cycles with a range ≥ y",ylabel:"range ("+run.units[j]+")",
    series:[{x:rf.target.count,y:rf.target.range,color:"#111",width:1.6},{x:rf.result.count,y:rf.result.range,color:chColor(j),width:1.4}],
    legend:[{label:"target",color:"#111"},{label:"drive "+run.head.shown,color:chColor(j)}]});});}
function restPlots(run,box,ri){var r=run.rest,pd=r.per_drive||{},ks=Object.keys(pd).map(Number).sort(function(a,b){return a-b;});
  if(r.final){var f=r.final;box.appendChild(el("div",{"class":"verdict "+(f.ok?"ok":"bad"),style:"font-size:15px",text:"Final drive "+(f.ok?"at rest at both ends":"NOT at rest: "+f.over.join("; "))}));}
  if(ks.length)box.appendChild(table(["drive","at rest","|x| at an end (µm)","|x′| (mm/s)","|x″| (m/s²)"],ks.map(function(k){var a=pd[String(k)];
    return [k,{html:a.ok?"<span class=yes>yes</span>":"<span class=no>no</span>"},a.position_m.map(function(v){return fmt(v*1e6,2);}).join(" / "),a.velocity_mps.map(function(v){return fmt(v*1e3,3);}).join(" / "),a.acceleration_mps2.map(function(v){return fmt(v,3);}).join(" / ")];})));
  else box.appendChild(el("p",{"class":"note",text:"The file keeps the final drive only (a run file of before the record of each drive)."}));
  if(!r.final)return;var f=r.final,grid=el("div",{"class":"grid"});box.appendChild(grid);
  box.insertBefore(el("p",{"class":"note",text:"limits at the first and last sample: |x| ≤ "+fmt(f.limits.position_m*1e6,1)+" µm, |x′| ≤ "+fmt(f.limits.velocity_mps*1e3,2)+" mm/s, |x″| ≤ "+fmt(f.limits.acceleration_mps2,2)+" m/s² (per corner FL / FR / RR / RL)"}),grid);
  function ser(trs){return trs.map(function(tr,j){return {tr:tr,color:chColor(j),width:1.2};});}
  var leg=f.names.map(function(n,j){return {label:n,color:chColor(j)};});
  new Plot(grid,{title:"final drive (whole record)",series:ser(f.whole),xlabel:"s",ylabel:"m",group:"drive"+ri,legend:leg,shade:[[-1e9,run.time.window_s[0]],[run.time.window_s[1],1e9]]});
  new Plot(grid,{title:"final drive: first "+fmt(f.first[0]?decode(f.first[0]).length/f.fs:1,1)+" s",series:ser(f.first),xlabel:"s",ylabel:"m",group:"first"+ri});
  new Plot(grid,{title:"final drive: last second of the lead-out",series:ser(f.last),xlabel:"s",ylabel:"m",group:"last"+ri});}
function predictionPlots(run,box){var recs=run.records,ks=recs.map(function(r){return r.iteration;}),has=recs.some(function(r){return r.predicted_error_pct;});
  var grid=el("div",{"class":"grid"});box.appendChild(grid);
  if(has){var ser=[];run.channels.forEach(function(c,j){ser.push({x:ks,y:recs.map(function(r){return r.error_pct[c];}),color:chColor(j),width:1.6,marker:true});
      ser.push({x:ks,y:recs.map(function(r){return r.predicted_error_pct&&r.predicted_error_pct[c];}),color:chColor(j),width:1.2,dash:[5,4],marker:true});});
    new Plot(grid,{title:"rms error %: measured (solid) and predicted by the law's model (dashed)",series:ser,ylog:true,xint:true,xlabel:"drive",ylabel:"%",
      legend:run.channels.map(function(c,j){return {label:c,color:chColor(j)};})});}
  var pre=recs.filter(function(r){return r.preplay&&r.preplay.predicted_peak;});
  if(pre.length){["peak","rms"].forEach(function(q){var ser=[];run.channels.forEach(function(c,j){var ks2=pre.map(function(r){return r.iteration;});
        ser.push({x:ks2,y:pre.map(function(r){var p=r.preplay;return p["played_"+q][c]/p["target_"+q][c];}),color:chColor(j),width:1.6,marker:true});
        ser.push({x:ks2,y:pre.map(function(r){var p=r.preplay;return p["predicted_"+q][c]/p["target_"+q][c];}),color:chColor(j),width:1.2,dash:[5,4],marker:true});});
      new Plot(grid,{title:q+" / target's: played (solid) and predicted before playing (dashed)",series:ser,xint:true,xlabel:"drive",ylabel:"ratio",hlines:[{y:1,color:"#666",fit:true}],
        legend:run.channels.map(function(c,j){return {label:c,color:chColor(j)};})});});
    box.appendChild(table(["drive"].concat(run.channels.map(function(c){return esc(c)+"<br><small>peak predicted / played / target</small>";})),pre.map(function(r){var p=r.preplay;
      return [r.iteration].concat(run.channels.map(function(c){return sig(p.predicted_peak[c])+" / "+sig(p.played_peak[c])+" / "+sig(p.target_peak[c]);}));})));}
  if(!has&&!pre.length)box.appendChild(el("p",{"class":"note",text:"No prediction in the records (the classic law makes none; the pre-play check is in run files from issue 15 on)."}));}
function results(box){var rs=D.results;if(!rs||!rs.length)return;var s=el("section",{"class":"run"});s.appendChild(el("h2",{text:"Campaign results (results.json)"}));
  s.appendChild(table(["controller","speed","method","drives","to 5 %","to 2 %","final error %","contraction","run file"],rs.map(function(r){
    return [esc(r.controller),esc(r.speed),esc(r.method),r.iterations_played,r.iterations_to_5pct==null?"not reached":r.iterations_to_5pct,r.iterations_to_2pct==null?"not reached":r.iterations_to_2pct,fmt(r.final_error_pct),fmt(r.contraction,3),esc(String(r.run_file||"").split("/").pop())];})));box.appendChild(s);}
function section(run,ri,main){var s=el("section",{"class":"run",id:"run"+ri});main.appendChild(s);
  s.appendChild(el("h2",{text:run.head.file}));var v=verdict(run);s.appendChild(v.node);
  var top=el("div",{"class":"top"});s.appendChild(top);top.appendChild(facts(run));
  var zoom=function(){};var sumBox=el("div");top.appendChild(sumBox);
  s.appendChild(el("h3",{text:"Error per drive, every criterion"}));var g1=el("div",{"class":"grid"});s.appendChild(g1);criteria(run,g1);acceptance(run,s);
  s.appendChild(el("h3",{text:"Target and response in time"}));var tb=el("div");s.appendChild(tb);zoom=timePlots(run,tb,ri);
  sumBox.appendChild(summary(run,v.res,function(a,b){zoom(a,b);}));
  if(!run.head.records_kept)sumBox.appendChild(el("p",{"class":"note",text:"This run file keeps the result's responses only (written before the record of each drive): the time plots and PSDs show that drive."}));
  s.appendChild(el("h3",{text:"PSD (Welch, in the band, test part)"}));var g2=el("div",{"class":"grid"});s.appendChild(g2);psdPlots(run,g2);
  s.appendChild(el("h3",{text:"Damage"}));var g3=el("div",{"class":"grid"});s.appendChild(g3);damagePlots(run,g3);
  s.appendChild(el("h3",{text:"Drive at rest at both ends"}));var rb=el("div");s.appendChild(rb);restPlots(run,rb,ri);
  s.appendChild(el("h3",{text:"Prediction beside measurement"}));var pb=el("div");s.appendChild(pb);predictionPlots(run,pb);}
function build(){var main=document.getElementById("main");results(main);
  if(D.runs.length>1){var s=el("section",{"class":"run"});s.appendChild(el("h2",{text:D.runs.length+" runs"}));
    s.appendChild(table(["run","controller","law","status","drives","result","worst channel (result)","final drive at rest"],D.runs.map(function(r,i){var h=r.head,res=h.result!=null?rec(r,h.result):null,w=null,wv=-Infinity;
      if(res)r.channels.forEach(function(c){var v=res.error_pct[c];if(v!=null&&v>wv){wv=v;w=c;}});var fin=r.rest&&r.rest.final;
      return [{node:el("a",{href:"#run"+i,text:h.file})},esc(h.controller),esc(h.method),{html:h.converged?"<span class=yes>converged</span>":"<span class=no>not converged</span>"},h.drives_played,h.result==null?"–":h.result,
        {html:w?esc(w)+" "+fmt(wv)+" %":"–",cls:res?cls(wv,h.tol_pct):""},{html:fin?(fin.ok?"<span class=yes>yes</span>":"<span class=no>no</span>"):"–"}];})));main.appendChild(s);}
  D.runs.forEach(function(r,i){try{section(r,i,main);}catch(e){errors++;msgs.push(r.head.file+": "+e.message);}});
  plots.forEach(function(p){p.draw();});ready=true;status();
  var t=null;window.addEventListener("resize",function(){clearTimeout(t);t=setTimeout(function(){plots.forEach(function(p){p.draw();});},150);});}
build();
window.rpcReport={plots:plots};      // for a test in the browser: the plots and their views
})();
"""
