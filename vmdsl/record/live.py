class LiveStream: pass
