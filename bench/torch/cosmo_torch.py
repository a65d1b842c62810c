"""COSMO (DESIGN §5) in plain PyTorch eager, written independently of the
Rust crate but following its modules one for one, so that weights exported
by `cosmo bench --export` (burn names, linear weights [in, out]) run here
unchanged. The selective scans are the usual sequential loop over time
(Mamba's selective_scan_ref); CS3's text parts and the cross-attention keys
and values of the text run once per episode, as in the Rust crate.
"""

import math

import torch
import torch.nn.functional as F

MASKED = -1.0e9


class Cosmo:
    def __init__(self, params, cfg):
        self.p = params  # name -> tensor, burn layout
        self.cfg = cfg
        self.d = cfg["hidden"]
        self.heads = cfg["heads"]
        self.eps = cfg["ln_eps"]
        self.n_state = cfg["ssm_state"]
        self.rank = cfg["dt_rank"] or math.ceil(self.d / 16)

    # -- primitives -------------------------------------------------------
    def lin(self, name, x):
        y = x @ self.p[name + ".weight"]
        b = self.p.get(name + ".bias")
        return y if b is None else y + b

    def ln(self, name, x):
        return F.layer_norm(x, (x.shape[-1],), self.p[name + ".gamma"], self.p[name + ".beta"], self.eps)

    def key_values(self, name, kv):  # -> (k^T [B,H,hd,Sk], v [B,H,Sk,hd])
        b, sk, d = kv.shape
        h = self.heads
        hd = d // h
        k = self.lin(name + ".key", kv).view(b, sk, h, hd).transpose(1, 2)
        v = self.lin(name + ".value", kv).view(b, sk, h, hd).transpose(1, 2)
        return k.transpose(2, 3), v

    def attn(self, name, q_in, kv, mask_add, bias=None, kv_done=None):
        b, sq, d = q_in.shape
        h = self.heads
        hd = d // h
        q = self.lin(name + ".query", q_in).view(b, sq, h, hd).transpose(1, 2)
        k_t, v = kv_done if kv_done is not None else self.key_values(name, kv)
        logits = q @ k_t * (1.0 / math.sqrt(hd)) + mask_add
        if bias is not None:
            logits = logits + bias.unsqueeze(1)
        ctx = torch.softmax(logits, -1) @ v
        return self.lin(name + ".out", ctx.transpose(1, 2).reshape(b, sq, d))

    def ffn(self, name, x):
        return self.lin(name + ".fc2", F.gelu(self.lin(name + ".fc1", x)))

    def layer(self, name, x, mask_add, bias=None, pre_ln=False):
        if pre_ln:
            h = self.ln(name + ".attn_norm", x)
            x = x + self.attn(name + ".attn", h, h, mask_add, bias)
            return x + self.ffn(name + ".ffn", self.ln(name + ".ffn_norm", x))
        x = self.ln(name + ".attn_norm", x + self.attn(name + ".attn", x, x, mask_add, bias))
        return self.ln(name + ".ffn_norm", x + self.ffn(name + ".ffn", x))

    def cross_modal(self, name, x, mask_add, bias, text_kv, text_mask_add):
        a = self.attn(name + ".cross.attn", x, None, text_mask_add, kv_done=text_kv)
        x = self.ln(name + ".cross.norm", x + a)
        return self.layer(name + ".layer", x, mask_add, bias)

    @staticmethod
    def mask_add(mask):  # [B,S] bool -> [B,1,1,S]
        return ((~mask).float() * MASKED)[:, None, None, :]

    # -- selective scan -----------------------------------------------------
    @staticmethod
    def bidirectional(mask):
        """Index over 2S steps: [x_0..x_(n-1), x_(n-1)..x_0, pad], and its validity."""
        b, s = mask.shape
        n = mask.sum(1, keepdim=True)
        j = torch.arange(2 * s).expand(b, 2 * s)
        idx = torch.where(j >= n, 2 * n - 1 - j, j)
        valid = j < 2 * n
        return idx.masked_fill(~valid, 0), valid

    @staticmethod
    def gather(x, idx):
        return torch.gather(x, 1, idx[:, :, None].expand(-1, -1, x.shape[2]))

    def prepare(self, name, u_in, valid, with_c):
        r, n = self.rank, self.n_state
        vm = valid[:, :, None].float()
        u = u_in * vm
        w = self.p[name + ".conv_weight"]  # [E, K]
        k = w.shape[1]
        e = u.shape[2]
        conv = F.conv1d(F.pad(u.transpose(1, 2), (k - 1, 0)), w[:, None, :], self.p[name + ".conv_bias"], groups=e)
        u = F.silu(conv.transpose(1, 2)) * vm
        proj = u @ self.p[name + ".x_proj.weight"]
        dt, bm = proj[..., :r], proj[..., r:r + n]
        cm = proj[..., r + n:r + 2 * n] if with_c else None
        delta = F.softplus(self.lin(name + ".dt_proj", dt)) * vm
        a = -torch.exp(self.p[name + ".a_log"])
        return u, delta, a, bm, cm

    @staticmethod
    def scan(u, delta, a, bm, cm, dskip):
        """y_t = C_t . h_t + D u_t, h_t = exp(delta_t A) h_(t-1) + delta_t B_t u_t."""
        bsz, t, e = u.shape
        decay = torch.exp(delta[..., None] * a)  # [B,T,E,N]
        inp = (delta * u)[..., None] * bm[:, :, None, :]
        h = u.new_zeros(bsz, e, a.shape[1])
        ys = []
        for i in range(t):
            h = decay[:, i] * h + inp[:, i]
            ys.append((h @ cm[:, i, :, None])[..., 0])
        return torch.stack(ys, 1) + u * dskip

    @staticmethod
    def final_state(u, delta, a, bm):
        bsz, t, e = u.shape
        decay = torch.exp(delta[..., None] * a)
        inp = (delta * u)[..., None] * bm[:, :, None, :]
        h = u.new_zeros(bsz, e, a.shape[1])
        for i in range(t):
            h = decay[:, i] * h + inp[:, i]
        return h

    def rss(self, name, x, mask):
        s = x.shape[1]
        e = self.p[name + ".out_proj.weight"].shape[0]
        xz = self.lin(name + ".in_proj", x)
        xi, z = xz[..., :e], xz[..., e:]
        idx, valid = self.bidirectional(mask)
        u, delta, a, bm, cm = self.prepare(name + ".core", self.gather(xi, idx), valid, True)
        y = self.scan(u, delta, a, bm, cm, self.p[name + ".core.d"])
        n = mask.sum(1, keepdim=True)
        j = torch.arange(s).expand(x.shape[0], s)
        mirror = (2 * n - 1 - j).masked_fill(~mask, 0)
        y = y[:, :s] + self.gather(y, mirror)
        out = self.lin(name + ".out_proj", y * F.silu(z))
        return self.ln(name + ".norm", x + out)

    def cs3_text(self, name, text, mask):
        idx, valid = self.bidirectional(mask)
        u_in = self.lin(name + ".in_proj_y", self.gather(text, idx))
        u, delta, a, bm, _ = self.prepare(name + ".core", u_in, valid, False)
        h = self.final_state(u, delta, a, bm)
        last = (2 * mask.sum(1) - 1).clamp_min(0)
        u_last = u[torch.arange(u.shape[0]), last]
        return h, u_last

    def cs3(self, name, x, ct):
        h, u_last = ct
        c = self.lin(name + ".c_proj", x[:, :1])  # [B,1,N]
        o = (h * c).sum(2)[:, None, :] + (u_last * self.p[name + ".core.d"])[:, None, :]
        g = F.silu(self.lin(name + ".in_proj_x", x))
        return self.ln(name + ".norm", x + self.lin(name + ".out_proj", g * o))

    # -- encoders -----------------------------------------------------------
    def text(self, ids, mask):
        b, l = ids.shape
        e = "text.embeddings."
        x = (self.p[e + "word_embeddings.weight"][ids] + self.p[e + "position_embeddings.weight"][:l][None]
             + self.p[e + "token_type_embeddings.weight"][0])
        x = self.ln(e + "layer_norm", x)
        ma = self.mask_add(mask)
        for i in range(self.cfg["text_layers"]):
            x = self.layer(f"text.layers.{i}", x, ma)
        return x

    def views(self, feats, loc, nav):
        v = "view_embedding."
        x = (self.ln(v + "img_norm", self.lin(v + "img", feats)) + self.ln(v + "loc_norm", self.lin(v + "loc", loc))
             + self.p[v + "nav_type.weight"][nav])
        return self.ln(v + "norm", x)

    def node_encoder(self, tokens, mask):
        ma = self.mask_add(mask)
        x = tokens
        for i in range(self.cfg["node_layers"]):
            x = self.layer(f"node_encoder.layers.{i}", x, ma, pre_ln=True)
        x = self.ln("node_encoder.final_norm", x)
        m = mask[:, :, None].float()
        return x, (x * m).sum(1) / m.sum(1).clamp_min(1.0)

    def branch(self, which, x, mask, bias, ep):
        stages = self.cfg[which + "_stages"]
        ma = self.mask_add(mask)
        cs3 = iter(ep["cs3_" + which])
        kvs = iter(ep["kv_" + which])
        for i, st in enumerate(stages):
            name = f"{which}.stages.{i}"
            if st == "self_attn":
                x = self.layer(name, x, ma, bias)
            elif st == "cs3":
                x = self.cs3(name, x, next(cs3))
            elif st == "rss":
                x = self.rss(name, x, mask)
            elif st == "cross_modal":
                x = self.cross_modal(name, x, ma, bias, next(kvs), ep["text_mask_add"])
            else:
                raise ValueError(f"stage {st} is not part of COSMO")
        return x

    def head(self, name, x):
        h = self.ln(name + ".norm", F.relu(self.lin(name + ".fc1", x)))
        return self.lin(name + ".fc2", h)[..., 0]

    # -- episode ------------------------------------------------------------
    def begin_episode(self, text):
        b, l = text["batch"], text["len"]
        ids = torch.tensor(text["ids"]).view(b, l)
        mask = torch.tensor(text["mask"]).view(b, l)
        enc = self.text(ids, mask)
        cs3, kv = {}, {}
        for which in ("global", "local"):
            stages = list(enumerate(self.cfg[which + "_stages"]))
            cs3[which] = [self.cs3_text(f"{which}.stages.{i}", enc, mask)
                          for i, s in stages if s == "cs3"]
            # Cross-attention keys and values of the text, once per episode.
            kv[which] = [self.key_values(f"{which}.stages.{i}.cross.attn", enc)
                         for i, s in stages if s == "cross_modal"]
        return {"batch": b, "text": enc, "text_mask_add": self.mask_add(mask),
                "cs3_global": cs3["global"], "cs3_local": cs3["local"],
                "kv_global": kv["global"], "kv_local": kv["local"],
                "obs": {}, "nodes": {}}

    def step(self, ep, pano, mp):
        b, v, g, d = ep["batch"], pano["tokens"], mp["tokens"], self.d
        tp, tm = as_tensors(pano, mp)
        feats, loc, nav, pmask = tp["feats"], tp["loc"], tp["nav_types"], tp["mask"]
        views = self.views(feats, loc, nav)
        encoded, pooled = self.node_encoder(views, pmask)
        kinds = mp["kinds"]
        ids = mp["node_ids"]
        for r in range(b):
            cur = ids[r * g + kinds[r * g:(r + 1) * g].index("current")]
            for t in range(v):
                if pano["mask"][r * v + t]:
                    ep["obs"][(r, cur, t)] = views[r, t]
            ep["nodes"][(r, cur)] = pooled[r]

        # Ghost vectors: the node encoder over each ghost's observations.
        lists = [[ep["obs"][(i // g, o[0], o[1])] for o in mp["ghost_observers"][i]]
                 for i, k in enumerate(kinds) if k == "ghost"]
        ghost_vecs = []
        if lists:
            m = max(len(x) for x in lists)
            zero = views.new_zeros(d)
            toks = torch.stack([torch.stack(x + [zero] * (m - len(x))) for x in lists])
            gm = torch.tensor([[k < len(x) for k in range(m)] for x in lists])
            ghost_vecs = list(self.node_encoder(toks, gm)[1])
        zero = views.new_zeros(d)
        rows, gi = [], 0
        for i, k in enumerate(kinds):
            if k in ("stop", "pad"):
                rows.append(zero)
            elif k == "ghost":
                rows.append(ghost_vecs[gi])
                gi += 1
            else:
                rows.append(ep["nodes"][(i // g, ids[i])])
        map_x = torch.stack(rows).view(b, g, d)

        map_mask, pos, steps = tm["map_mask"], tm["pos"], tm["step_ids"]
        x = map_x + self.p["step_embedding.weight"][steps] + self.ln("global_pos_norm", self.lin("global_pos", pos))
        bias = self.lin("graph_bias", tm["dist"])[..., 0]
        gx = self.branch("global", x, map_mask, bias, ep)

        lpos = tp["local_pos"]
        tokens = torch.cat([encoded.new_zeros(b, 1, d), encoded], 1)
        lx = tokens + self.ln("local_pos_norm", self.lin("local_pos", lpos))
        lmask = torch.cat([torch.ones(b, 1, dtype=torch.bool), pmask], 1)
        lx = self.branch("local", lx, lmask, None, ep)
        return self.heads_out(gx, lx, pano, mp)

    def heads_out(self, gx, lx, pano, mp):
        b, g, d = gx.shape
        v = pano["tokens"]
        gs = self.head("global_head", gx)
        ls = self.head("local_head", lx)
        w = torch.sigmoid(self.head("fuse_head", torch.cat([gx[:, :1], lx[:, :1]], 2)))  # [B,1]
        routing = torch.zeros(b, v + 1, g)
        fvalid = torch.zeros(b, g, dtype=torch.bool)
        lvalid = torch.zeros(b, v + 1, dtype=torch.bool)
        for r in range(b):
            kinds = mp["kinds"][r * g:(r + 1) * g]
            routing[r, 0, 0] = 1.0
            lvalid[r, 0] = True
            is_cand = [False] * g
            visited = []
            for t in range(v):
                i = r * v + t
                if not pano["mask"][i] or pano["nav_types"][i] != 1 or pano["cand_map_token"][i] < 1:
                    continue
                lvalid[r, 1 + t] = True
                node = pano["cand_map_token"][i]
                if node < g and kinds[node] == "ghost":
                    is_cand[node] = True
                    routing[r, 1 + t, node] = 1.0
                else:
                    visited.append(1 + t)
            for t, k in enumerate(kinds):
                fvalid[r, t] = t == 0 or k == "ghost"
                if k == "ghost" and not is_cand[t]:
                    for l in visited:
                        routing[r, l, t] = 1.0
        lw = ls * (1 - w)
        fused = (gs * w + (lw[:, None, :] @ routing)[:, 0]).masked_fill(~fvalid, MASKED)
        return {"fused": fused, "global": (gs * w).masked_fill(~fvalid, MASKED),
                "local": lw.masked_fill(~lvalid, MASKED)}

    def episode_loss(self, text, steps, targets):
        ep = self.begin_episode(text)
        total = 0.0
        for (pano, mp), tgt in zip(steps, targets):
            out = self.step(ep, pano, mp)
            lp = torch.log_softmax(out["fused"], 1)
            total = total - lp.gather(1, torch.tensor(tgt)[:, None]).mean()
        return total


def as_tensors(pano, mp):
    """The step's array inputs as tensors, converted once per input dict
    (the Rust side likewise receives them as flat host vectors)."""
    if "_t" not in pano:
        b, v = pano["batch"], pano["tokens"]
        pano["_t"] = {
            "feats": torch.tensor(pano["feats"]).view(b, v, pano["feat_dim"]),
            "loc": torch.tensor(pano["loc"]).view(b, v, 7),
            "nav_types": torch.tensor(pano["nav_types"]).view(b, v),
            "mask": torch.tensor(pano["mask"]).view(b, v),
            "local_pos": torch.tensor(pano["local_pos"]).view(b, v + 1, 14),
        }
    if "_t" not in mp:
        b, g = mp["batch"], mp["tokens"]
        mp["_t"] = {
            "map_mask": torch.tensor([k != "pad" for k in mp["kinds"]]).view(b, g),
            "pos": torch.tensor(mp["pos"]).view(b, g, 7),
            "step_ids": torch.tensor(mp["step_ids"]).view(b, g),
            "dist": torch.tensor(mp["dist"]).view(b, g, g, 1),
        }
    return pano["_t"], mp["_t"]


def load(weights_path, cfg, requires_grad=False, device="cpu"):
    from safetensors.torch import load_file

    params = {k: v.float().contiguous().requires_grad_(requires_grad)
              for k, v in load_file(weights_path, device=str(device)).items()}
    return Cosmo(params, cfg)
